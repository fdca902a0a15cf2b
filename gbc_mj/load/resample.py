"""Resampling of motions onto one uniform time grid t_k = k / f_out, k = 0 … ⌊(N−1)·f_out/f_in⌋.

Every joint rotation (and the root) is interpolated by SLERP with hemisphere alignment, translation linearly,
all on the *same* grid, so rotations and translations can never differ in length (the upstream ±1-frame bug).
Resampling to the same rate returns the input unchanged.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gbc_mj.errors import InvalidMotion
from gbc_mj.transforms import quat_continuity, quat_slerp, quat_to_rotvec, rotvec_to_quat
from gbc_mj.types import HumanMotion

# Relative rate difference below which two rates count as equal (AMASS stores e.g. 120.00005 Hz).
_SAME_RATE_RTOL = 1e-6


def same_rate(fps_in: float, fps_out: float) -> bool:
    """True when the two rates are equal within a relative 1e-6."""
    return abs(fps_in - fps_out) <= _SAME_RATE_RTOL * max(fps_in, fps_out)


def time_grid(n_src: int, fps_in: float, fps_out: float) -> tuple[np.ndarray, np.ndarray]:
    """Source frame index and fraction of every output sample.

    Args:
        n_src: number of source frames N (>= 2).
        fps_in, fps_out: source and target rates [Hz].

    Returns:
        i0: (M,) int, the source frame at or before each output time (<= N - 2).
        frac: (M,) in [0, 1], the position between frames i0 and i0 + 1.
    """
    if n_src < 2:
        raise InvalidMotion(f"resampling needs at least 2 frames, got {n_src}")
    if not (math.isfinite(fps_in) and math.isfinite(fps_out) and fps_in > 0 and fps_out > 0):
        raise InvalidMotion(f"resampling rates must be positive, got {fps_in!r} -> {fps_out!r}")
    m = int(math.floor((n_src - 1) * fps_out / fps_in + 1e-9)) + 1
    s = np.arange(m) * (fps_in / fps_out)  # source-frame coordinate of t_k
    s = np.minimum(s, n_src - 1)
    i0 = np.minimum(np.floor(s).astype(np.int64), n_src - 2)
    return i0, s - i0


def resample_linear(x: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear interpolation of (N, ...) samples onto the output grid -> (M, ...)."""
    x = np.asarray(x, dtype=np.float64)
    if same_rate(fps_in, fps_out):
        return x.copy()
    i0, f = time_grid(x.shape[0], fps_in, fps_out)
    f = f.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - f) * x[i0] + f * x[i0 + 1]


def resample_quat(q: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """SLERP of (N, ..., 4) wxyz quaternions onto the output grid -> (M, ..., 4), sign-continuous in time."""
    q = quat_continuity(np.asarray(q, dtype=np.float64), axis=0)
    if same_rate(fps_in, fps_out):
        return q
    i0, f = time_grid(q.shape[0], fps_in, fps_out)
    f = np.broadcast_to(f.reshape((-1,) + (1,) * (q.ndim - 2)), (f.shape[0],) + q.shape[1:-1])
    return quat_slerp(q[i0], q[i0 + 1], f)


def resample_rotvec(aa: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """SLERP of (N, ..., 3) rotation vectors [rad] -> (M, ..., 3) canonical rotation vectors (|θ| <= π)."""
    aa = np.asarray(aa, dtype=np.float64)
    if same_rate(fps_in, fps_out):
        return aa.copy()
    # No sign-continuity pass (as resample_quat does): each SLERP aligns its own pair's hemisphere and the
    # rotation vectors are canonical, so signs never matter here; only the source frames the grid uses convert.
    i0, f = time_grid(aa.shape[0], fps_in, fps_out)
    q = rotvec_to_quat(aa[: int(i0[-1]) + 2])
    f = np.broadcast_to(f.reshape((-1,) + (1,) * (aa.ndim - 2)), (f.shape[0],) + aa.shape[1:-1])
    return quat_to_rotvec(quat_slerp(q[i0], q[i0 + 1], f))


def resample_motion(motion: HumanMotion, target_fps: float) -> HumanMotion:
    """The clip on the grid t_k = k / target_fps (identity when the rate already matches).

    ``source_fps`` is kept; ``dt`` becomes 1 / target_fps.

    Raises:
        InvalidMotion: non-positive target rate.
    """
    if not (math.isfinite(target_fps) and target_fps > 0):
        raise InvalidMotion(f"{motion.source_path or 'motion'}: target fps must be positive, got {target_fps!r}")
    fin = motion.fps
    if same_rate(fin, target_fps):
        return motion
    rot = np.concatenate((motion.root_orient_aa[:, None], motion.pose_body_aa), axis=1)
    rot = resample_rotvec(rot, fin, target_fps)
    hand = None if motion.pose_hand_aa is None else resample_rotvec(motion.pose_hand_aa, fin, target_fps)
    return dataclasses.replace(
        motion, root_orient_aa=rot[:, 0], pose_body_aa=rot[:, 1:], pose_hand_aa=hand,
        trans_w=resample_linear(motion.trans_w, fin, target_fps), dt=1.0 / target_fps)
