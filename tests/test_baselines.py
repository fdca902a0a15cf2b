"""Per-frame mink baselines of the retargeting benchmark: they track reachable targets; GMR's targets and costs."""

from __future__ import annotations

import sys
from pathlib import Path

import mujoco
import numpy as np

from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.retarget.api import keypoint_errors, robot_keypoints_rel, shape_fit
from gbc_mj.retarget.fit import human_keypoints_robot_frame
from gbc_mj.smpl_joints import BODY_JOINT_NAMES
from gbc_mj.transforms import mat_to_quat, quat_angle_between

# The baselines are benchmark code (validation/baselines.py), not part of the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "validation"))
from baselines import gmr_ik_per_frame, gmr_targets, gmr_task_costs, mink_ik_per_frame  # noqa: E402


def _trajectory(robot, frames: int = 25) -> np.ndarray:
    """A smooth trajectory inside the limits (reachable by construction), 50 fps."""
    lim = np.asarray(robot.joint_limits)
    rng = np.random.default_rng(3)
    t = np.arange(frames)[:, None] / 50.0
    mid, half = lim.mean(1), 0.25 * (lim[:, 1] - lim[:, 0]) / 2
    return np.clip(mid + half * np.sin(3 * t + rng.uniform(0, 6, size=lim.shape[0])), lim[:, 0], lim[:, 1])


def _robot_targets(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root-relative keypoints and keypoint-body orientations of the robot itself at q (root at the origin)."""
    data = mujoco.MjData(robot.model)
    quats = []
    for row in robot.qpos_from(np.zeros((len(q), 3)), np.tile([1.0, 0.0, 0.0, 0.0], (len(q), 1)), q):
        data.qpos[:] = row
        mujoco.mj_kinematics(robot.model, data)
        quats.append(mat_to_quat(data.xmat[np.asarray(robot.mapping_body_ids)].reshape(-1, 3, 3)))
    return robot_keypoints_rel(robot, q), np.asarray(quats)


def test_lean_mink_tracks_reachable_keypoints(g1) -> None:
    q_true = _trajectory(g1)
    pos, _ = _robot_targets(g1, q_true)
    q = mink_ik_per_frame(g1, pos, q_init=q_true[0])
    err = keypoint_errors(g1, q, pos)
    lim = np.asarray(g1.joint_limits)
    assert err.mean() < 0.005 and err.max() < 0.03  # [m]
    assert np.all(q >= lim[:, 0] - 1e-6) and np.all(q <= lim[:, 1] + 1e-6)


def test_gmr_configuration_tracks_consistent_pose_targets(g1) -> None:
    q_true = _trajectory(g1)
    pos, quat = _robot_targets(g1, q_true)
    stats: dict = {}
    q = gmr_ik_per_frame(g1, pos, quat, q_init=q_true[0], stats=stats)
    err = keypoint_errors(g1, q, pos)
    assert err.mean() < 0.01 and err.max() < 0.04  # [m]
    # two tables, each one step at least and at most 11
    assert 2 * len(q) <= stats["steps"] <= 22 * len(q)
    _, quat_got = _robot_targets(g1, q)
    assert np.degrees(quat_angle_between(quat_got, quat)).mean() < 3.0


def test_gmr_task_costs_follow_the_g1_tables(g1) -> None:
    c = gmr_task_costs(g1)
    names = [BODY_JOINT_NAMES[int(i)] for i in g1.mapping_human_idx]
    assert c.shape == (2, len(names), 2)
    np.testing.assert_array_equal(c[:, 0], [[100, 10], [100, 5]])  # root
    toe = names.index("L_Toe")
    np.testing.assert_array_equal(c[:, toe], [[100, 10], [100, 50]])
    # one orientation task per body: the ankle point shares the toe point's body
    ankle = names.index("L_Ankle")
    assert g1.mapping_body_ids[ankle] == g1.mapping_body_ids[toe]
    assert np.all(c[:, ankle, 1] == 0) and c[1, ankle, 0] == 10
    knee = names.index("L_Knee")
    np.testing.assert_array_equal(c[:, knee], [[0, 10], [10, 5]])


def test_gmr_targets_agree_with_the_ik_reference_at_the_rest_pose(g1) -> None:
    fit = shape_fit(g1, builtin_skeleton())
    rest = np.repeat(np.asarray(fit.rest_pose_aa)[None], 4, axis=0)
    pos, quat = gmr_targets(g1, rest, fit)
    np.testing.assert_allclose(pos, human_keypoints_robot_frame(rest, fit.skeleton, np.asarray(g1.mapping_human_idx),
                                                                fit.scale))
    assert quat.shape == (4, len(g1.mapping_human_idx), 4)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-9)
    # the rest pose's position and orientation targets are reachable together: the GMR solver holds them
    q = gmr_ik_per_frame(g1, pos, quat, q_init=np.asarray(g1.default_joint_pos))
    assert keypoint_errors(g1, q, pos)[-1].max() < 0.01
