"""Rotations on numpy arrays: wxyz quaternions (..., 4), rotation vectors (..., 3), matrices (..., 3, 3).

Conversions that have subtle branches (matrix -> quaternion, quaternion -> rotation vector near pi) go through
scipy's ``Rotation`` with ``scalar_first=True``; everything else is plain vectorised numpy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gbc_mj import rowops

# R_c: SMPL body axes -> robot base axes (x->y, y->z, z->x); the same rotation in wxyz and xyzw readings.
QUAT_SMPL_TO_ROBOT = np.array([0.5, 0.5, 0.5, 0.5])
GRAVITY_DIR_W = np.array([0.0, 0.0, -1.0])


def _flat(x: np.ndarray, tail: int) -> tuple[np.ndarray, tuple[int, ...]]:
    x = np.asarray(x, dtype=np.float64)
    return x.reshape(-1, tail), x.shape[:-1]


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    return q / rowops.norm(q, keepdims=True)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (= inverse of a unit quaternion) (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (..., 4), broadcasting."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]  # plain indexing: np.moveaxis costs ~10 us
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q)·v for unit q (..., 4) and v (..., 3), broadcasting."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross3(u, v)
    return v + w * t + cross3(u, t)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis of (..., 3) arrays, broadcasting; the same arithmetic as ``np.cross`` (equal
    results) without its axis handling, which costs more than the products on the per-clip arrays here."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q)ᵀ·v: a world vector expressed in the body frame."""
    return quat_rotate(quat_conj(q), v)


def quat_to_mat(q: np.ndarray, *, normalize: bool = True) -> np.ndarray:
    """(..., 4) wxyz -> (..., 3, 3). ``normalize=False`` for quaternions known to be unit (MuJoCo's ``xquat``)
    skips the normalisation."""
    if normalize:
        q = quat_normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.stack(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ),
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) wxyz with w >= 0."""
    m = np.asarray(m, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(m.shape[:-2] + (4,))


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) [rad] -> (..., 4) wxyz, exact near 0."""
    r = np.asarray(r, dtype=np.float64)
    theta = rowops.norm(r, keepdims=True)
    half = 0.5 * theta
    # sin(θ/2)/θ with its Taylor series near 0.
    small = theta < 1e-8
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / np.where(small, 1.0, theta))
    return np.concatenate((np.cos(half), r * k), axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> canonical rotation vectors (..., 3) with |θ| <= π (the w >= 0 representative).

    θ = 2·atan2(|v|, w) is exact across the whole range (no acos near 0 or π); θ/|v| uses its series near 0.
    """
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = rowops.norm(v, keepdims=True)
    w = q[..., :1]
    theta = 2.0 * np.arctan2(s, w)
    small = s < 1e-8
    # θ/s = 2/w · (1 + s²/(3w²)) for small s (series of atan); w ~ 1 there. The series is evaluated on a w that
    # is 1 outside that branch, so the discarded lanes cannot overflow (w ~ 1e-300 with s ~ 1).
    ws = np.where(small & (w != 0), w, 1.0)
    k = np.where(small, 2.0 / ws * (1.0 + s**2 / (3.0 * ws**2)), theta / np.where(small, 1.0, s))
    return v * k


def rotvec_to_mat(r: np.ndarray) -> np.ndarray:
    return quat_to_mat(rotvec_to_quat(r))


def mat_to_rotvec(m: np.ndarray) -> np.ndarray:
    return quat_to_rotvec(mat_to_quat(m))


def quat_continuity(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` so consecutive quaternions have a non-negative dot product (same rotations)."""
    q = np.moveaxis(np.asarray(q, dtype=np.float64), axis, 0).copy()
    if q.shape[0] < 2:
        return np.moveaxis(q, 0, axis)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate((np.zeros((1,) + dots.shape[1:], dtype=bool), dots < 0), axis=0)
    parity = np.cumsum(flips, axis=0) % 2 == 1
    q[parity] *= -1.0
    return np.moveaxis(q, 0, axis)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Shortest-arc SLERP between unit quaternions (..., 4) at fractions t (...), hemisphere aligned."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


def yaw_of_quat(q: np.ndarray) -> np.ndarray:
    """Heading ψ = atan2(R[1,0], R[0,0]) [rad] of each rotation (...,), exact for tilted frames too."""
    m = quat_to_mat(q)
    return np.arctan2(m[..., 1, 0], m[..., 0, 0])


def quat_from_yaw(yaw: np.ndarray) -> np.ndarray:
    """Rotations about +z by ``yaw`` [rad] (...,) -> (..., 4)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    h = 0.5 * yaw
    z = np.zeros_like(h)
    return np.stack((np.cos(h), z, z, np.sin(h)), axis=-1)


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle [rad] between rotations a and b (...,)."""
    d = np.abs(np.sum(quat_normalize(a) * quat_normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))
