"""Initial-pose (heading) normalisation and robust ground alignment (Known errors C7, B5, B6).

- :func:`normalize_initial_pose`: one rigid planar transform G for the whole clip, so that frame 0 is at x = y = 0
  with zero heading and its height kept: R'_t = Rz(-ψ₀)·R_t, p'_t = Rz(-ψ₀)·p_t + t_G, t_G = -Rz(-ψ₀)·p₀ with
  t_G.z = 0, and ψ₀ = atan2(R₀[1,0], R₀[0,0]), exact even when frame 0 is tilted.
- :func:`robust_ground_offset`: the height to subtract from the root so that stance-phase soles sit on z = 0, a
  low percentile of stance-frame sole heights rather than the global minimum (one glitch frame cannot lift the clip).
"""

from __future__ import annotations

import logging

import numpy as np

from gbc_mj.errors import InvalidMotion
from gbc_mj.transforms import (
    quat_from_yaw,
    quat_mul,
    quat_rotate,
    quat_to_rotvec,
    rotvec_to_quat,
    yaw_of_quat,
)
from gbc_mj.types import RobotMotion

log = logging.getLogger(__name__)

# Percentile of the stance-frame sole heights taken as the ground level: the median (not the minimum, as upstream
# does, spec B6). One glitch frame cannot move it, and flat stance frames end on the floor: heel-strike/toe-off
# tilts dip a sole edge below the flat-stance level, so a low percentile would leave every flat stance frame
# hovering above the 1 cm simulator contact tolerance. What remains is measured by the penetration check.
DEFAULT_GROUND_PERCENTILE = 50.0
# Fewer stance samples than this are not trusted: fall back to the lowest foot of every frame.
MIN_STANCE_SAMPLES = 5


def heading_transform(root_pos0_w: np.ndarray, root_quat0_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The planar transform G of :func:`normalize_initial_pose` from frame 0: (yaw quaternion (4,), t_G (3,))."""
    psi0 = float(yaw_of_quat(np.asarray(root_quat0_w, dtype=np.float64)))
    qz = quat_from_yaw(-psi0)
    t_g = -quat_rotate(qz, np.asarray(root_pos0_w, dtype=np.float64))
    t_g[2] = 0.0
    return qz, t_g


def apply_planar_transform(qz: np.ndarray, t_g: np.ndarray, pos_w: np.ndarray, quat_w: np.ndarray,
                           human_root_aa: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Apply p' = Rz·p + t, R' = Rz·R (and the human root orientation, a world rotation too) to every frame."""
    pos = quat_rotate(qz, pos_w) + t_g
    quat = quat_mul(qz, quat_w)
    hum = None
    if human_root_aa is not None:
        hum = quat_to_rotvec(quat_mul(qz, rotvec_to_quat(human_root_aa)))
    return pos, quat, hum


def normalize_initial_pose(motion: RobotMotion) -> RobotMotion:
    """Frame 0 at x = y = 0 and zero heading, z kept; the same rigid transform applied to every frame.

    The human root orientation in ``human_pose_aa[:, :3]`` (a world rotation) gets the same heading change, so
    ``poses`` stays consistent with the robot root.

    Returns:
        A new :class:`RobotMotion` (``meta["initial_pose"]`` records ψ₀ [rad] and the xy shift [m]).
    """
    qz, t_g = heading_transform(motion.root_pos_w[0], motion.root_quat_w[0])
    pos, quat, hum = apply_planar_transform(qz, t_g, motion.root_pos_w, motion.root_quat_w,
                                            motion.human_pose_aa[:, :3])
    pose = motion.human_pose_aa.copy()
    pose[:, :3] = hum
    psi0 = -2.0 * float(np.arctan2(qz[3], qz[0]))
    meta = dict(motion.meta)
    meta["initial_pose"] = {"heading0_rad": psi0, "shift_xy_m": [float(t_g[0]), float(t_g[1])]}
    return motion.replace(root_pos_w=pos, root_quat_w=quat, human_pose_aa=pose, meta=meta)


def robust_ground_offset(sole_height_m: np.ndarray, stance: np.ndarray | None = None,
                         percentile: float = DEFAULT_GROUND_PERCENTILE, sole_offset_m: float = 0.0) -> float:
    """Ground level [m] under the feet: subtract it from the root z so stance soles rest on z = 0 (B6).

    Args:
        sole_height_m: (T, F) height of each foot's sole (lowest contact point / geom-floor distance) above the
            current z = 0 [m]. Non-finite entries are ignored.
        stance: (T, F) bool, frames where the foot is believed to be in stance, or None.
        percentile: percentile of the stance-frame heights taken as the ground level [0-100].
        sole_offset_m: distance of the sole below the measured point (``foot_ground_offset``, B5) [m]; subtracted
            from every height.

    Returns:
        The offset [m] (positive = the clip floats and must be lowered). With no stance mask, or fewer than 5
        finite stance samples, the percentile is taken over the lowest foot of every frame instead (walking clips
        have a foot on the ground in most frames).

    Raises:
        InvalidMotion: no finite height at all.
    """
    h = np.asarray(sole_height_m, dtype=np.float64)
    if h.ndim == 1:
        h = h[:, None]
    if h.ndim != 2:
        raise InvalidMotion(f"robust_ground_offset: sole_height_m must be (T, F), got shape {h.shape}")
    h = h - float(sole_offset_m)
    finite = np.isfinite(h)
    if not finite.any():
        raise InvalidMotion("robust_ground_offset: no finite sole height in the clip")
    if not 0.0 <= percentile <= 100.0:
        raise InvalidMotion(f"robust_ground_offset: percentile must be in [0, 100], got {percentile}")
    if stance is not None:
        st = np.asarray(stance, dtype=bool).reshape(h.shape) & finite
        if int(st.sum()) >= MIN_STANCE_SAMPLES:
            return float(np.percentile(h[st], percentile))
        log.info("robust_ground_offset: only %d stance samples; using the lowest foot per frame", int(st.sum()))
    lowest = np.min(np.where(finite, h, np.inf), axis=1)
    lowest = lowest[np.isfinite(lowest)]
    return float(np.percentile(lowest, percentile))
