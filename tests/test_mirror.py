"""Left/right mirroring: involution, root/joint/foot rules, human pose, and the built-in robot when available."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from _post_fixtures import walking_motion

from gbc_mj.derivatives import derive_kinematics
from gbc_mj.errors import ConfigError
from gbc_mj.post.mirror import mirror_human_pose, mirror_motion
from gbc_mj.robot.registry import DEFAULT_ROBOT
from gbc_mj.transforms import quat_angle_between, quat_to_mat, rotvec_to_mat, yaw_of_quat

M = np.diag([1.0, -1.0, 1.0])
MS = np.diag([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class Rules:
    perm: np.ndarray
    sign: np.ndarray
    foot_perm: np.ndarray


# j0 waist yaw (sign), j1/j2 left/right pitch (swap), j3/j4 left/right roll (swap + sign), j5 centre pitch.
RULES = Rules(perm=np.array([0, 2, 1, 4, 3, 5]), sign=np.array([-1.0, 1, 1, -1, -1, 1]), foot_perm=np.array([1, 0]))


def test_mirror_twice_is_identity_exactly() -> None:
    m = walking_motion()
    mm = mirror_motion(mirror_motion(m, RULES), RULES)
    for name in ("root_pos_w", "root_quat_w", "joint_pos", "joint_pos_raw", "foot_contact", "foot_contact_sim",
                 "keypoint_error_m"):
        np.testing.assert_array_equal(getattr(mm, name), getattr(m, name), err_msg=name)
    np.testing.assert_allclose(mm.human_pose_aa, m.human_pose_aa, atol=1e-12)
    assert mm.meta == m.meta and mm.title == m.title


def test_root_joints_feet_rules() -> None:
    m = walking_motion()
    f = mirror_motion(m, RULES)
    np.testing.assert_array_equal(f.root_pos_w[:, 1], -m.root_pos_w[:, 1])
    np.testing.assert_allclose(quat_to_mat(f.root_quat_w), M @ quat_to_mat(m.root_quat_w) @ M, atol=1e-12)
    np.testing.assert_allclose(yaw_of_quat(f.root_quat_w), -yaw_of_quat(m.root_quat_w), atol=1e-12)
    np.testing.assert_array_equal(f.joint_pos[:, 0], -m.joint_pos[:, 0])
    np.testing.assert_array_equal(f.joint_pos[:, 1], m.joint_pos[:, 2])
    np.testing.assert_array_equal(f.joint_pos[:, 3], -m.joint_pos[:, 4])
    np.testing.assert_array_equal(f.foot_contact, m.foot_contact[:, ::-1])
    assert f.meta["mirrored"] is True
    # Derived keys recomputed from the mirrored primaries mirror consistently.
    k, kf = derive_kinematics(m), derive_kinematics(f)
    np.testing.assert_allclose(kf.lin_vel_w, k.lin_vel_w * [1, -1, 1], atol=1e-12)
    np.testing.assert_allclose(kf.ang_vel_b, k.ang_vel_b * [-1, 1, -1], atol=1e-9)  # pseudo-vector
    np.testing.assert_allclose(kf.projected_gravity_b, k.projected_gravity_b * [1, -1, 1], atol=1e-12)


def test_human_pose_mirror_matches_matrix_definition(rng: np.random.Generator) -> None:
    pose = rng.normal(scale=0.8, size=(10, 66))
    out = mirror_human_pose(pose)
    r = rotvec_to_mat(pose[:, :3])
    np.testing.assert_allclose(rotvec_to_mat(out[:, :3]), M @ r @ MS, atol=1e-12)
    body, obody = pose[:, 3:].reshape(10, 21, 3), out[:, 3:].reshape(10, 21, 3)
    # L_Hip (22-list index 1 -> 21-list 0) takes R_Hip's mirrored rotation; Torso (index 3 -> 2) is mirrored in place.
    np.testing.assert_allclose(rotvec_to_mat(obody[:, 0]), MS @ rotvec_to_mat(body[:, 1]) @ MS, atol=1e-12)
    np.testing.assert_allclose(rotvec_to_mat(obody[:, 2]), MS @ rotvec_to_mat(body[:, 2]) @ MS, atol=1e-12)
    # A robot-upright human (R = R_c) stays upright and facing forward when mirrored.
    rc = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
    assert np.allclose(M @ rc @ MS, rc)


def test_bad_rules() -> None:
    m = walking_motion()
    with pytest.raises(ConfigError, match="no mirror rules"):
        mirror_motion(m, None)
    with pytest.raises(ConfigError, match="own inverse"):
        mirror_motion(m, Rules(np.array([1, 2, 0, 3, 4, 5]), np.ones(6), np.array([1, 0])))
    with pytest.raises(ConfigError, match="signs"):
        mirror_motion(m, Rules(RULES.perm, np.array([1.0, -1, 1, 1, 1, 1]), np.array([1, 0])))
    with pytest.raises(ConfigError, match="foot perm"):
        mirror_motion(m, Rules(RULES.perm, RULES.sign, np.array([0, 0])))


def test_builtin_robot_mirror_is_involution(request: pytest.FixtureRequest) -> None:
    robot = request.getfixturevalue(DEFAULT_ROBOT)  # the default built-in, compiled once per session (conftest)
    rng = np.random.default_rng(1)
    n, f = len(robot.dof_names), len(robot.foot_names)
    lim = np.asarray(robot.joint_limits)
    q = rng.uniform(np.maximum(lim[:, 0], -1), np.minimum(lim[:, 1], 1), size=(30, n))
    base = walking_motion(t=30, n=n, feet=f)
    m = base.replace(dof_names=robot.dof_names, joint_pos=q, joint_pos_raw=q, foot_names=robot.foot_names)
    mm = mirror_motion(mirror_motion(m, robot), robot.mirror)
    np.testing.assert_array_equal(mm.joint_pos, m.joint_pos)
    np.testing.assert_array_equal(mm.foot_contact, m.foot_contact)
    assert quat_angle_between(mm.root_quat_w, m.root_quat_w).max() == 0.0
