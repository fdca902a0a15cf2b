"""Tests of gbc_mj.post.contact_fix: planted stance feet, soles above the floor, limits, fidelity."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from gbc_mj.derivatives import finite_difference
from gbc_mj.load.amass import motion_from_arrays
from gbc_mj.post.contact_fix import (
    ContactFixConfig,
    fix_contacts,
    foot_targets,
    leg_chains,
    solve_leg_restart,
    swing_clearance,
)
from gbc_mj.post.human_contacts import human_contacts
from gbc_mj.post.process import postprocess
from gbc_mj.retarget.api import keypoint_errors_of, retarget, robot_keypoints_rel
from gbc_mj.samples import SampleSpec, sample_clips
from gbc_mj.sim.replay import ReplayConfig, replay
from gbc_mj.transforms import quat_to_mat
from gbc_mj.types import RobotMotion

DT = 0.02


@pytest.fixture(scope="module")
def robot(g1):
    """The session's G1 (conftest), under the name these tests use."""
    return g1


def _standing(robot, t: int = 100) -> RobotMotion:
    q = np.tile(robot.default_joint_pos, (t, 1))
    root = np.tile([0.0, 0.0, robot.standing_root_height_m], (t, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1))
    return RobotMotion(robot=robot.name, dof_names=robot.dof_names, dt=DT, joint_pos=q, joint_pos_raw=q.copy(),
                       root_pos_w=root, root_quat_w=quat, human_pose_aa=np.zeros((t, 66)),
                       foot_names=robot.foot_names)


def _mj_soles(robot, m: RobotMotion) -> tuple[np.ndarray, np.ndarray]:
    """Oracle: (T, F) lowest sole-corner z and (T, F, 3) foot body positions from MuJoCo mj_kinematics."""
    model = robot.model
    data = mujoco.MjData(model)
    qpos = robot.qpos_from(m.root_pos_w, m.root_quat_w, m.joint_pos)
    low = np.zeros((m.num_frames, len(robot.foot_names)))
    pos = np.zeros((m.num_frames, len(robot.foot_names), 3))
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=float)
    for k in range(m.num_frames):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        for f, geoms in enumerate(robot.foot_geom_ids):
            zs = []
            for g in geoms:
                corners = data.geom_xpos[g] + (signs * model.geom_size[g]) @ data.geom_xmat[g].reshape(3, 3).T
                zs.append(corners[:, 2].min())
            low[k, f] = min(zs)
            pos[k, f] = data.xpos[model.geom_bodyid[geoms[0]]]
    return low, pos


def test_leg_chain_fk_matches_mujoco(robot) -> None:
    rng = np.random.default_rng(0)
    m = _standing(robot, 5)
    lim = robot.joint_limits
    q = rng.uniform(np.maximum(lim[:, 0], -1), np.minimum(lim[:, 1], 1), size=m.joint_pos.shape)
    quat = rng.normal(size=(5, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    m = m.replace(joint_pos=q, joint_pos_raw=q, root_quat_w=quat, root_pos_w=rng.normal(size=(5, 3)))
    _, pos = _mj_soles(robot, m)
    for f, ch in enumerate(leg_chains(robot)):
        p, _, jac, _ = ch.fk(m.root_pos_w, quat_to_mat(quat), q, jac=True)
        np.testing.assert_allclose(p, pos[:, f], atol=1e-9)
        # analytic Jacobian vs central differences (position rows)
        for j, col in enumerate(ch.cols):
            dq = np.zeros_like(q)
            dq[:, col] = 1e-6
            fd = (ch.fk(m.root_pos_w, quat_to_mat(quat), q + dq)[0] - ch.fk(m.root_pos_w, quat_to_mat(quat),
                                                                            q - dq)[0]) / 2e-6
            np.testing.assert_allclose(jac[:, :3, j], fd, atol=1e-6)


def _sliding_walk(robot) -> tuple[RobotMotion, np.ndarray]:
    """Standing pose whose root drifts forward and sinks: both feet slide and penetrate if nothing is done."""
    m = _standing(robot, 100)
    root = m.root_pos_w.copy()
    t = np.arange(100) * DT
    root[:, 0] += 0.15 * t  # 0.15 m/s drift: the feet slide with the root
    root[:, 2] -= 0.02 + 0.01 * np.sin(3 * t)  # 1-3 cm too low
    return m.replace(root_pos_w=root), np.ones((100, 2), dtype=bool)


def test_planted_feet_stay_planted_and_above_floor(robot) -> None:
    m, _ = _sliding_walk(robot)
    low0, pos0 = _mj_soles(robot, m)
    assert low0.min() < -0.015  # the input penetrates
    out = fix_contacts(robot, m, None, ContactFixConfig(ground_align=False))
    low, pos = _mj_soles(robot, out)
    speed = np.linalg.norm(finite_difference(pos[..., :2], DT), axis=-1)
    assert out.meta["contact_fix"]["stance_fraction"] == [1.0, 1.0]
    assert speed.max() < 0.01  # < 1 cm/s horizontal in stance (input: 0.15 m/s)
    assert low.min() > -1e-3  # analytic oracle: no sole corner below the floor
    assert np.abs(low).max() < 2e-3  # and flat on it (stance)
    lim = robot.joint_limits
    assert (out.joint_pos >= lim[:, 0] - 1e-12).all() and (out.joint_pos <= lim[:, 1] + 1e-12).all()
    np.testing.assert_array_equal(out.joint_pos_raw, m.joint_pos_raw)
    info = out.meta["contact_fix"]
    assert info["max_joint_change_rad"] > 0.01 and np.isfinite(info["mean_root_change_m"])


def test_joint_limits_respected_under_hard_targets(robot) -> None:
    m, _ = _sliding_walk(robot)
    root = m.root_pos_w.copy()
    root[:, 0] += np.linspace(0, 0.8, 100)  # the planted feet end up far behind: limits and reach bind
    out = fix_contacts(robot, m.replace(root_pos_w=root), None, ContactFixConfig(ground_align=False))
    lim = robot.joint_limits
    assert (out.joint_pos >= lim[:, 0] - 1e-12).all() and (out.joint_pos <= lim[:, 1] + 1e-12).all()
    low, _ = _mj_soles(robot, out)
    assert low.min() > -2e-3
    assert np.isfinite(out.joint_pos).all()


def test_already_valid_motion_is_almost_unchanged(robot) -> None:
    m = _standing(robot, 60)
    out = fix_contacts(robot, m, None)
    assert np.abs(out.joint_pos - m.joint_pos).max() < 2e-3
    assert np.abs(out.root_pos_w - m.root_pos_w).max() < 2e-3


def test_swing_keeps_keypoints_and_clears_floor(robot) -> None:
    """A foot lifted 10 cm and swinging (never slow near the floor) keeps its pose: no stance, no change."""
    m = _standing(robot, 80)
    q = m.joint_pos.copy()
    t = np.arange(80) * DT
    q[:, 0] += 0.3 * np.sin(2 * np.pi * 1.0 * t)  # left hip pitch swings
    q[:, 3] += 0.8  # left knee bent: left foot well above the floor
    m = m.replace(joint_pos=q, joint_pos_raw=q)
    out = fix_contacts(robot, m, None, ContactFixConfig(ground_align=False))

    kp0, kp1 = robot_keypoints_rel(robot, m.joint_pos), robot_keypoints_rel(robot, out.joint_pos)
    left = [i for i, b in enumerate(robot.mapping_body_ids) if "left_ankle" in robot.model.body(int(b)).name]
    assert left and np.abs(kp1[:, left] - kp0[:, left]).max() < 0.01  # swing foot keypoints within 1 cm
    low, _ = _mj_soles(robot, out)
    assert low.min() > -1e-3


@pytest.fixture(scope="module")
def sample_walk(robot):
    spec = SampleSpec("w", "walk", 2.0, speed=1.0, step_length=0.5, arm_swing=0.2)
    h = motion_from_arrays(sample_clips(50.0, specs=(spec,))["w"], source_path="w.npz", target_fps=50.0)
    m = postprocess(retarget(robot, h, method="ik"), robot)
    labels = human_contacts(h, float(m.meta["scale"]), ContactFixConfig().contacts)
    return h, m, fix_contacts(robot, m, labels)


def test_human_stance_source_on_sample_walk(robot, sample_walk) -> None:
    h, m, out = sample_walk
    info = out.meta["contact_fix"]
    assert info["stance_source"] == "human" and 0.3 < min(info["stance_fraction"]) < 1.0
    low, pos = _mj_soles(robot, out)
    assert low.min() > -2e-3

    st = human_contacts(h, float(m.meta["scale"]), ContactFixConfig().contacts).stance
    speed = np.linalg.norm(finite_difference(pos[..., :2], m.dt), axis=-1)
    interior = st & np.roll(st, 1, axis=0) & np.roll(st, -1, axis=0)
    interior[:2] = interior[-2:] = False  # np.roll wraps around the clip ends
    # reachable stance frames are planted (the 8 Hz smoothing of the correction leaves ~1-2 cm/s at stance
    # transitions); late stance of a long step can hit the ankle/reach limits (few frames)
    assert np.median(speed[interior]) < 0.005 and np.percentile(speed[interior], 90) < 0.02
    assert speed[interior].max() < 0.1


def test_torque_relevant_smoothness_on_sample_walk(robot, sample_walk) -> None:
    """The fix must not create the acceleration spikes inverse dynamics turns into torque: peak leg-joint and root-z
    accelerations stay within 1.5x the input's (the 4-frame-blend version reached 2.4x on this walk)."""
    _, m, out = sample_walk
    legs = np.concatenate([c.cols for c in leg_chains(robot)])

    def acc(x: np.ndarray) -> np.ndarray:
        return np.abs(finite_difference(finite_difference(x, DT), DT))

    assert acc(out.joint_pos[:, legs]).max() <= 1.5 * acc(m.joint_pos[:, legs]).max()
    assert acc(out.root_pos_w[:, 2]).max() <= 1.5 * acc(m.root_pos_w[:, 2]).max() + 0.5
    # and it still changes the legs (the bound is not met by doing nothing)
    assert out.meta["contact_fix"]["max_joint_change_rad"] > 0.05


def test_swing_clearance_everywhere_out_of_stance(robot) -> None:
    """Out of stance a sole keeps the clearance (flights too: the simulator must see the human's flights, no
    fewer contacts and no more); it ramps to the floor over clearance_ramp_s at touch-down, and stance is 0."""
    ch = leg_chains(robot)[0]
    t = 60
    p0 = np.zeros((t, 3))
    p0[:, 0] = np.linspace(0.0, 1.2, t)  # 1 m/s forward, sole just above the floor
    p0[:, 2] = -ch.sole_pts[:, 2].min() + 0.002
    r0 = np.tile(np.eye(3), (t, 1, 1))
    cfg = ContactFixConfig()
    lifted, _ = foot_targets(p0, r0, np.zeros(t, dtype=bool), None, ch, blend_frames=10, dt=DT, cfg=cfg)
    np.testing.assert_allclose(lifted[:, 2] - p0[:, 2], cfg.swing_clearance_m - 0.002, atol=1e-12)
    stance = np.zeros(t, dtype=bool)
    stance[30:45] = True
    need = swing_clearance(stance, DT, cfg)
    ramp = int(round(cfg.clearance_ramp_s / DT))
    assert (need[stance] == 0).all() and need[:30 - ramp].min() == cfg.swing_clearance_m
    np.testing.assert_allclose(need[30 - np.arange(1, ramp + 1)], cfg.swing_clearance_m * np.arange(1, ramp + 1)
                               / ramp)  # ramped down into touch-down
    np.testing.assert_allclose(need[45:45 + ramp], need[29:29 - ramp:-1])  # up again after lift-off, symmetric


def test_straight_knee_trap_restarts_bent(robot) -> None:
    """A foot target that needs a bent knee, from a knee held straight at its limit: the restart reaches it."""
    ch = leg_chains(robot)[0]
    lim = np.asarray(robot.joint_limits)
    t = 6
    q_goal = np.tile(robot.default_joint_pos, (t, 1))
    q_goal[:, ch.cols[3]] = np.linspace(0.6, 1.2, t)  # knee bent (the 4th hinge of the G1 leg)
    root_p = np.tile([0.0, 0.0, 0.75], (t, 1))
    root_r = np.tile(np.eye(3), (t, 1, 1))
    pt, rt, _, _ = ch.fk(root_p, root_r, q_goal)
    q0 = q_goal.copy()
    q0[:, ch.cols] = 0.0
    q0[:, ch.cols[3]] = lim[ch.cols[3], 0]  # straight, at the knee's limit
    cfg = ContactFixConfig()
    q = solve_leg_restart(ch, (root_p, root_r), q0, (pt, rt), lim=lim, cfg=cfg,
                          q_bent=np.asarray(robot.default_joint_pos))
    p, _, _, _ = ch.fk(root_p, root_r, q)
    assert np.linalg.norm(p - pt, axis=1).max() < 1e-3
    assert (q[:, ch.cols] >= lim[ch.cols, 0] - 1e-12).all() and (q[:, ch.cols] <= lim[ch.cols, 1] + 1e-12).all()


def test_exported_keypoint_error_from_the_replay_equals_mj_kinematics(robot, sample_walk) -> None:
    """The report's exported keypoint error reuses the replay's body poses: the same numbers as a fresh
    mj_kinematics pass (root-relative, root frame), and it sees the contact fix's leg changes."""
    h, m, out = sample_walk
    res = replay(robot, out, ReplayConfig())
    a = keypoint_errors_of(robot, h, out.joint_pos)
    b = keypoint_errors_of(robot, h, out.joint_pos, replay=res)
    np.testing.assert_allclose(b, a, atol=1e-9)
    assert not np.allclose(a, keypoint_errors_of(robot, h, m.joint_pos))
