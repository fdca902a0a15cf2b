"""Analytic checks of every derived key: ramp, constant yaw rate, tilted static pose, pure roll, gravity."""

from __future__ import annotations

import numpy as np
import pytest

from gbc_mj.derivatives import (
    angular_velocity_world,
    derive_kinematics,
    finite_difference,
    projected_gravity,
    quat_log,
)
from gbc_mj.transforms import quat_from_yaw, quat_mul, quat_to_mat, rotvec_to_quat
from gbc_mj.types import RobotMotion

DT = 0.02


def _motion(pos: np.ndarray, quat: np.ndarray, q: np.ndarray) -> RobotMotion:
    t = pos.shape[0]
    return RobotMotion(robot="r", dof_names=tuple(f"j{i}" for i in range(q.shape[1])), dt=DT, joint_pos=q,
                       joint_pos_raw=q, root_pos_w=pos, root_quat_w=quat, human_pose_aa=np.zeros((t, 66)))


def test_constant_velocity_ramp() -> None:
    t = np.arange(50) * DT
    v = np.array([0.8, -0.3, 0.05])
    pos = v * t[:, None] + [1.0, 2.0, 0.7]
    yaw = 0.6
    quat = np.tile(quat_from_yaw(yaw), (50, 1))
    q = np.stack((0.5 * t, -2.0 * t), axis=1)
    k = derive_kinematics(_motion(pos, quat, q))
    np.testing.assert_allclose(k.lin_vel_w, np.tile(v, (50, 1)), atol=1e-12)
    rz = quat_to_mat(quat_from_yaw(yaw))
    np.testing.assert_allclose(k.lin_vel_b, np.tile(rz.T @ v, (50, 1)), atol=1e-12)
    np.testing.assert_allclose(k.joint_vel, np.tile([0.5, -2.0], (50, 1)), atol=1e-12)  # rad/s, ×fps not ÷fps
    np.testing.assert_allclose(k.ang_vel_w, 0.0, atol=1e-12)


@pytest.mark.parametrize("rate", [0.5, -2.0, 10.0])
def test_constant_yaw_rate_every_frame(rate: float) -> None:
    t = np.arange(60) * DT
    quat = quat_from_yaw(rate * t + 3.0)  # crosses ±π: rotation-vector wrap must not matter
    quat[1::2] *= -1.0  # hemisphere flips must not matter either
    w = angular_velocity_world(quat, DT)
    np.testing.assert_allclose(w, np.tile([0, 0, rate], (60, 1)), atol=1e-10)
    k = derive_kinematics(_motion(np.zeros((60, 3)), quat, np.zeros((60, 1))))
    np.testing.assert_allclose(k.ang_vel_b, np.tile([0, 0, rate], (60, 1)), atol=1e-10)  # z axis shared


def test_pure_roll_body_and_world() -> None:
    t = np.arange(40) * DT
    yaw = 1.1
    roll = 0.9 * t
    quat = quat_mul(quat_from_yaw(yaw), rotvec_to_quat(np.stack((roll, 0 * t, 0 * t), axis=1)))
    k = derive_kinematics(_motion(np.zeros((40, 3)), quat, np.zeros((40, 1))))
    np.testing.assert_allclose(k.ang_vel_b, np.tile([0.9, 0, 0], (40, 1)), atol=1e-10)
    np.testing.assert_allclose(k.ang_vel_w, np.tile([0.9 * np.cos(yaw), 0.9 * np.sin(yaw), 0], (40, 1)), atol=1e-10)


def test_tilted_static_pose() -> None:
    quat = np.tile(rotvec_to_quat(np.array([0.3, -0.4, 1.2])), (20, 1))
    k = derive_kinematics(_motion(np.tile([0.1, 0.2, 0.8], (20, 1)), quat, np.ones((20, 3))))
    for arr in (k.lin_vel_w, k.lin_vel_b, k.ang_vel_w, k.ang_vel_b, k.joint_vel):
        np.testing.assert_allclose(arr, 0.0, atol=1e-12)
    r = quat_to_mat(quat[0])
    np.testing.assert_allclose(k.projected_gravity_b, np.tile(r.T @ [0, 0, -1], (20, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(k.projected_gravity_b, axis=1), 1.0)


def test_gravity_level_and_nose_down() -> None:
    np.testing.assert_allclose(projected_gravity(np.array([1.0, 0, 0, 0])), [0, 0, -1])
    np.testing.assert_allclose(projected_gravity(quat_from_yaw(2.0)), [0, 0, -1], atol=1e-12)
    pitch = 0.4  # positive rotation about body y = nose down (x forward, z up)
    g = projected_gravity(rotvec_to_quat(np.array([0.0, pitch, 0.0])))
    np.testing.assert_allclose(g, [np.sin(pitch), 0.0, -np.cos(pitch)], atol=1e-12)
    assert g[0] > 0


def test_angular_velocity_matches_finite_difference_of_rotvec_small_motion(rng: np.random.Generator) -> None:
    # For rotations about a fixed axis, ω is the finite difference of the angle: same central/one-sided scheme.
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = np.cumsum(rng.normal(scale=0.02, size=30))
    quat = rotvec_to_quat(ang[:, None] * axis)
    w = angular_velocity_world(quat, DT)
    ref = finite_difference(ang, DT)[:, None] * axis
    np.testing.assert_allclose(w, ref, atol=1e-6)


def test_quat_log_small_and_large() -> None:
    r = np.array([[1e-14, 0, 0], [0.3, -0.2, 0.1], [0, 0, np.pi - 1e-9]])
    np.testing.assert_allclose(quat_log(rotvec_to_quat(r)), r, atol=1e-12)
    np.testing.assert_allclose(quat_log(-rotvec_to_quat(r[1])), r[1], atol=1e-12)


def test_short_sequences() -> None:
    np.testing.assert_array_equal(angular_velocity_world(np.array([[1.0, 0, 0, 0]]), DT), np.zeros((1, 3)))
    w = angular_velocity_world(quat_from_yaw(np.array([0.0, 0.1])), DT)
    np.testing.assert_allclose(w, [[0, 0, 5.0], [0, 0, 5.0]], atol=1e-12)
