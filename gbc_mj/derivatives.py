"""Every time derivative in gbc_mj comes from here (central differences, one-sided at the ends), taking dt [s].

Also the rotational derivative (world angular velocity from a quaternion trajectory, same scheme), the projected
gravity and :func:`derive_kinematics`, which computes every derived GBC key from a motion's primaries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gbc_mj import rowops
from gbc_mj.transforms import GRAVITY_DIR_W, quat_conj, quat_mul, quat_rotate_inverse

if TYPE_CHECKING:
    from gbc_mj.types import RobotMotion


def finite_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """d x / d t along axis 0 [units/s]; (T, ...) -> (T, ...).

    Second-order central differences inside, first-order one-sided at the two ends (numpy.gradient), so a
    linear ramp gives its exact slope on every frame.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 2:
        return np.zeros_like(x)
    if np.ndim(dt) != 0:
        return np.gradient(x, dt, axis=0)
    # numpy.gradient's uniform-spacing formulas, written out (the same operations, so bit-identical results;
    # np.gradient's generic axis/spacing handling costs ~10x the arithmetic on the short clips used here)
    out = np.empty_like(x)
    out[1:-1] = (x[2:] - x[:-2]) / (2.0 * dt)
    out[0] = (x[1] - x[0]) / dt
    out[-1] = (x[-1] - x[-2]) / dt
    return out


# ----------------------------------------------------------------------------------------------------------------
# Rotational derivatives, gravity and the full set of GBC derived keys (Known errors A3-A7).


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of unit quaternions (..., 4) on the w >= 0 hemisphere (shortest arc), exact near 0."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., :1] < 0, -q, q)
    w = q[..., 0]
    v = q[..., 1:]
    n = rowops.norm(v)
    small = n < 1e-12
    k = np.where(small, 2.0 / np.where(w > 0, w, 1.0), 2.0 * np.arctan2(n, w) / np.where(small, 1.0, n))
    return v * k[..., None]


def angular_velocity_world(quat_w: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity ω_w [rad/s] of a rotation trajectory, (T, 4) wxyz -> (T, 3).

    Same scheme as :func:`finite_difference`: central inside, ω_t = log(q_{t+1} ⊗ q_{t-1}⁻¹) / (2 dt), and
    one-sided at the ends, log(q_1 ⊗ q_0⁻¹) / dt and log(q_{T-1} ⊗ q_{T-2}⁻¹) / dt. The relative rotation is put on
    the w >= 0 hemisphere, so the sign of either quaternion does not matter. A constant-rate spin gives its exact
    rate on every frame (for |ω|·2dt < π).
    """
    q = np.asarray(quat_w, dtype=np.float64)
    t = q.shape[0]
    out = np.zeros((t, 3))
    if t < 2:
        return out
    out[0] = quat_log(quat_mul(q[1], quat_conj(q[0]))) / dt
    out[-1] = quat_log(quat_mul(q[-1], quat_conj(q[-2]))) / dt
    if t > 2:
        out[1:-1] = quat_log(quat_mul(q[2:], quat_conj(q[:-2]))) / (2.0 * dt)
    return out


def projected_gravity(quat_w: np.ndarray) -> np.ndarray:
    """Gravity direction in the body frame, g_b = Rᵀ·(0, 0, -1), (..., 4) -> (..., 3) unit vectors (A4).

    Upright gives (0, 0, -1); pitching the nose down (positive rotation about body y) gives a positive x.
    """
    q = np.asarray(quat_w, dtype=np.float64)
    return quat_rotate_inverse(q, np.broadcast_to(GRAVITY_DIR_W, q.shape[:-1] + (3,)))


@dataclass(frozen=True)
class Kinematics:
    """Every GBC derived key, from the primaries of a motion. Shapes (T, 3) unless noted.

    Attributes:
        lin_vel_w: root linear velocity, world [m/s] (``lin_vel_orig``).
        lin_vel_b: Rᵀ·lin_vel_w, full body frame (not yaw-only) [m/s] (``lin_vel``).
        ang_vel_w: root angular velocity, world [rad/s] (``ang_vel_world``).
        ang_vel_b: Rᵀ·ang_vel_w [rad/s] (``ang_vel``).
        projected_gravity_b: Rᵀ·(0, 0, -1), unit (``project_gravity``).
        joint_vel: (T, N) d(joint_pos)/dt [rad/s] (``actions_vel``).
    """

    lin_vel_w: np.ndarray
    lin_vel_b: np.ndarray
    ang_vel_w: np.ndarray
    ang_vel_b: np.ndarray
    projected_gravity_b: np.ndarray
    joint_vel: np.ndarray


def kinematics_from_arrays(root_pos_w: np.ndarray, root_quat_w: np.ndarray, joint_pos: np.ndarray,
                           dt: float) -> Kinematics:
    """:func:`derive_kinematics` on plain arrays: (T, 3) [m], (T, 4) wxyz, (T, N) [rad], dt [s]."""
    q = np.asarray(root_quat_w, dtype=np.float64)
    v_w = finite_difference(root_pos_w, dt)
    w_w = angular_velocity_world(q, dt)
    return Kinematics(
        lin_vel_w=v_w,
        lin_vel_b=quat_rotate_inverse(q, v_w),
        ang_vel_w=w_w,
        ang_vel_b=quat_rotate_inverse(q, w_w),
        projected_gravity_b=projected_gravity(q),
        joint_vel=finite_difference(joint_pos, dt),
    )


def derive_kinematics(motion: RobotMotion) -> Kinematics:
    """Every derived GBC key of a :class:`gbc_mj.types.RobotMotion`, from its root pose and joint angles."""
    return kinematics_from_arrays(motion.root_pos_w, motion.root_quat_w, motion.joint_pos, motion.dt)
