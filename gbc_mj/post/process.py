"""Post-processing of a retargeted motion, and the spec's ``TrackingDataPostProcess`` API done correctly.

:func:`postprocess` (pipeline stage 3) runs, in order: the length check, Hampel + zero-phase low-pass on the joint
angles at the data's own rate, a clamp to the joint limits, root orientation continuity + smoothing + renormalisation,
one low-pass of the root translation (each signal is filtered exactly once), initial-pose normalisation, and a final
finiteness check. Derived keys are not computed here; the exporter derives them from the result.

NaN policy: a :class:`RobotMotion` cannot hold NaN (it validates itself), so NaN repair happens on raw arrays with
:func:`repair_nans` (gaps of up to ``nan_max_gap_frames`` interpolated, longer ones rejected with the reason), which
the loaders, the retargeter and :class:`TrackingDataPostProcess` use before building containers.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gbc_mj.derivatives import angular_velocity_world, finite_difference, projected_gravity
from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.post.contacts import ContactConfig
from gbc_mj.post.filters import FilterConfig, filt, hampel, lowpass, savgol_window_frames, smooth_quat
from gbc_mj.post.ground import apply_planar_transform, heading_transform, normalize_initial_pose
from gbc_mj.post.loops import LoopConfig
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.transforms import (
    QUAT_SMPL_TO_ROBOT,
    quat_conj,
    quat_mul,
    quat_normalize,
    quat_rotate_inverse,
    quat_to_rotvec,
    rotvec_to_quat,
)
from gbc_mj.types import RobotMotion

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PostConfig:
    """Post-processing settings (defaults: upstream constants, corrected per the spec's Known errors)."""

    filter: FilterConfig = field(default_factory=FilterConfig)  # joints: Hampel + Butterworth 5 Hz, order 2
    root_smoothing: str = "savgol"  # "savgol" | "butter" | "none" (C6)
    root_smooth_window_s: float = 0.2  # Savitzky-Golay window: 0.2 s = 11 frames at 50 fps, upstream's (11, 3)
    root_smooth_polyorder: int = 3
    trans_hampel: bool = False  # upstream low-passes trans only; Hampel optional
    clamp_to_limits: bool = True  # F2: the filter can overshoot a limit the retargeter respected
    normalize_initial_pose: bool = True  # C7
    min_duration_s: float = 1.0  # E7: reject T < max(1 s·fps, smoothing window)
    nan_max_gap_frames: int = 5  # E6: "a few frames" (0.1 s at 50 fps) are interpolated; longer gaps reject
    contacts: ContactConfig = field(default_factory=ContactConfig)
    loops: LoopConfig = field(default_factory=LoopConfig)

    def __post_init__(self) -> None:
        if self.root_smoothing not in ("savgol", "butter", "none"):
            raise ConfigError(f"root_smoothing must be 'savgol', 'butter' or 'none', got {self.root_smoothing!r}")
        if self.nan_max_gap_frames < 0:
            raise ConfigError(f"nan_max_gap_frames must be >= 0, got {self.nan_max_gap_frames}")


def min_frames(dt: float, cfg: PostConfig | None = None) -> int:
    """Shortest clip [frames] post-processing accepts: max(min_duration_s·fps, the smoothing window)."""
    cfg = cfg or PostConfig()
    win = savgol_window_frames(cfg.root_smooth_window_s, dt, cfg.root_smooth_polyorder)
    return max(math.ceil(cfg.min_duration_s / dt - 1e-9), win if cfg.root_smoothing == "savgol" else 3)


def repair_nans(x: np.ndarray, max_gap_frames: int = 5, *, name: str = "signal") -> tuple[np.ndarray, int]:
    """Interpolate short runs of non-finite frames along axis 0; reject long ones.

    A frame is bad when any of its entries is non-finite. Interior gaps are linearly interpolated per channel; gaps
    touching an end are filled with the nearest good frame.

    Args:
        x: (T, ...) array. max_gap_frames: longest gap repaired. name: used in the error message.

    Returns:
        (repaired copy, number of frames repaired).

    Raises:
        InvalidMotion: a gap longer than ``max_gap_frames``, or no finite frame at all.
    """
    a = np.array(x, dtype=np.float64, copy=True)
    t = a.shape[0]
    flat = a.reshape(t, -1)
    bad = ~np.isfinite(flat).all(axis=1)
    if not bad.any():
        return a, 0
    if bad.all():
        raise InvalidMotion(f"{name}: every frame is non-finite")
    change = np.flatnonzero(np.diff(bad.astype(np.int8))) + 1
    starts = np.r_[0, change]
    lengths = np.diff(np.r_[starts, t])
    for s0, n in zip(starts, lengths, strict=True):
        if bad[s0] and n > max_gap_frames:
            raise InvalidMotion(f"{name}: {n} consecutive non-finite frames from frame {s0} "
                                f"(at most {max_gap_frames} are repaired)")
    good = np.flatnonzero(~bad)
    idx = np.flatnonzero(bad)
    for c in range(flat.shape[1]):
        flat[idx, c] = np.interp(idx, good, flat[good, c])  # np.interp holds the end values
    return flat.reshape(a.shape), int(idx.size)


def postprocess(motion: RobotMotion, robot: CompiledRobot | None = None, cfg: PostConfig | None = None) -> RobotMotion:
    """Filter, clamp, smooth and normalise a retargeted motion (pipeline stage 3).

    Args:
        motion: the retargeter's output (``joint_pos`` clamped, ``joint_pos_raw`` before clamping).
        robot: the ``CompiledRobot`` (for ``joint_limits`` (N, 2) [rad] and ``dof_names``), or None to skip the clamp.
        cfg: settings.

    Returns:
        A new :class:`RobotMotion`; ``meta["post"]`` records outlier counts and the clamp.

    Raises:
        InvalidMotion: the clip is shorter than :func:`min_frames`, or filtering produced non-finite values.
        ConfigError: the robot's DOF names differ from the motion's.
    """
    cfg = cfg or PostConfig()
    dt = motion.dt
    t = motion.num_frames
    need = min_frames(dt, cfg)
    if t < need:
        raise InvalidMotion(f"{motion.title or 'clip'}: {t} frames ({t * dt:.2f} s) is shorter than the {need} "
                            f"frames post-processing needs (max({cfg.min_duration_s} s, smoothing window))")
    q, outliers = filt(motion.joint_pos, dt, cfg.filter)
    clamped = 0.0
    if robot is not None and cfg.clamp_to_limits:
        names = tuple(getattr(robot, "dof_names", motion.dof_names))
        if names != motion.dof_names:
            raise ConfigError(f"postprocess: robot dof_names {names} differ from the motion's {motion.dof_names}")
        lim = np.asarray(robot.joint_limits, dtype=np.float64)
        lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.inf)
        hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.inf)
        clamped = float(np.mean(((q < lo) | (q > hi)).any(axis=1)))
        q = np.clip(q, lo, hi)
    quat = smooth_quat(motion.root_quat_w, dt, method=cfg.root_smoothing, window_s=cfg.root_smooth_window_s,
                       polyorder=cfg.root_smooth_polyorder, cutoff_hz=cfg.filter.cutoff_hz, order=cfg.filter.order)
    pos = motion.root_pos_w
    if cfg.trans_hampel:
        pos, _ = hampel(pos, cfg.filter.hampel_half_window, cfg.filter.hampel_n_sigma, cfg.filter.hampel_mad_floor)
    pos = lowpass(pos, cfg.filter.cutoff_hz, dt, cfg.filter.order, pad=cfg.filter.pad)
    for name, arr in (("joint_pos", q), ("root_pos_w", pos), ("root_quat_w", quat)):
        if not np.isfinite(arr).all():
            raise InvalidMotion(f"{motion.title or 'clip'}: post-processing produced non-finite {name}")
    meta = dict(motion.meta)
    meta["post"] = {"hampel_outliers": int(outliers.sum()), "hampel_outlier_frames": int(outliers.any(axis=1).sum()),
                    "clamped_frame_fraction": clamped, "filter_cutoff_hz": cfg.filter.cutoff_hz,
                    "filter_order": cfg.filter.order, "root_smoothing": cfg.root_smoothing}
    out = motion.replace(joint_pos=q, root_pos_w=pos, root_quat_w=quat, meta=meta)
    if cfg.normalize_initial_pose:
        out = normalize_initial_pose(out)
    return out


# ------------------------------------------------------------------------------------------------------------------
# The spec's TrackingDataPostProcess, on torch tensors or numpy arrays.

def _as_np(x: Any) -> tuple[np.ndarray, Any]:
    """(float64 numpy copy, a function that converts a result back to the input's kind, dtype and device)."""
    torch = sys.modules.get("torch")  # a tensor can only come from a caller that imported torch
    if torch is not None and isinstance(x, torch.Tensor):
        dtype, device = x.dtype, x.device
        arr = x.detach().to("cpu", torch.float64).numpy().copy()
        return arr, lambda y: torch.as_tensor(np.ascontiguousarray(y), dtype=dtype).to(device)
    arr = np.array(x, dtype=np.float64, copy=True)
    dt = np.asarray(x).dtype if np.asarray(x).dtype.kind == "f" else np.float64
    return arr, lambda y: np.asarray(y, dtype=dt)


class TrackingDataPostProcess:
    """The spec's post-processing class, implemented with the corrected formulas (torch tensors or numpy arrays).

    Differences from the spec, and why (gbc-converter-spec "Known errors"):

    - ``filt``: ``window_size`` is the Hampel *half*-width (C5); no ε added, input never modified (C3); scipy
      Butterworth + ``sosfiltfilt`` with odd padding p = min(T-1, 3× support), no normalisation or clamp (C1, C4);
      ``use_padding=False`` works (C2); the sample rate is the data's fps, not a config value (A9).
    - ``adjust_root_orient``: R_robot = R_amass·R_cᵀ, then hemisphere continuity and Savitzky–Golay (0.2 s, 3) on the
      quaternion with renormalisation, instead of a moving average on rotation vectors (C6).
    - ``transform_for_intial_pose`` (spec spelling; ``transform_for_initial_pose`` too): heading from
      ψ₀ = atan2(R₀[1,0], R₀[0,0]), exact for a tilted frame 0 (C7).
    - ``calc_lin_vel``: central differences; rotated by the orientation *as given* (the smoothed one that is written
      to the file), never re-filtered (A5, A6). ``calc_ang_vel``: central log-map differences of the orientation,
      not filtered afterwards (A7). Both return (T, 3) in the body frame.
    - Results come back as the input's type (torch dtype/device kept).
    """

    def __init__(self, filter_cfg: PostConfig | FilterConfig | None = None, fps: float = 50.0,
                 device: str = "cpu") -> None:
        if isinstance(filter_cfg, PostConfig):
            self.post_cfg = filter_cfg
        else:
            self.post_cfg = dataclasses.replace(PostConfig(), filter=filter_cfg or FilterConfig())
        self.cfg = self.post_cfg.filter
        if not fps > 0:
            raise ConfigError(f"fps must be positive, got {fps}")
        self.fps = float(fps)
        self.device = device

    def to(self, device: Any) -> TrackingDataPostProcess:
        """Spec compatibility (``.to(device)``): results follow the input tensor's device anyway."""
        self.device = str(device)
        return self

    def _dt(self, fps: float | None) -> float:
        return 1.0 / float(fps if fps is not None else self.fps)

    def filt(self, sequence: Any, use_padding: bool = True, window_size: int = 3, fps: float | None = None) -> Any:
        """Hampel (half-window ``window_size``) then zero-phase low-pass of a (T, D) sequence, at ``fps``."""
        x, back = _as_np(sequence)
        cfg = dataclasses.replace(self.cfg, hampel_half_window=int(window_size), pad=bool(use_padding))
        y, _ = filt(x, self._dt(fps), cfg)
        return back(y)

    def adjust_root_orient(self, root_orient: Any, fps: float | None = None) -> Any:
        """AMASS root rotation vectors (T, 3) -> smoothed robot-base rotation vectors (T, 3), canonical."""
        r, back = _as_np(root_orient)
        q = quat_mul(rotvec_to_quat(r), quat_conj(QUAT_SMPL_TO_ROBOT))
        p = self.post_cfg
        q = smooth_quat(q, self._dt(fps), method=p.root_smoothing, window_s=p.root_smooth_window_s,
                        polyorder=p.root_smooth_polyorder, cutoff_hz=self.cfg.cutoff_hz, order=self.cfg.order)
        return back(quat_to_rotvec(q))

    def transform_for_intial_pose(self, tsl: Any, rot_vec: Any) -> tuple[Any, Any]:
        """Frame 0 at x = y = 0 with zero heading, z kept: (trans (T, 3), rotation vectors (T, 3))."""
        p, back_p = _as_np(tsl)
        r, back_r = _as_np(rot_vec)
        q = rotvec_to_quat(r)
        qz, t_g = heading_transform(p[0], q[0])
        pos, quat, _ = apply_planar_transform(qz, t_g, p, q)
        return back_p(pos), back_r(quat_to_rotvec(quat))

    transform_for_initial_pose = transform_for_intial_pose

    def calc_lin_vel(self, trans: Any, orient: Any, fps: float | None = None) -> Any:
        """Body-frame linear velocity Rᵀ·d(trans)/dt [m/s], (T, 3), R from the rotation vectors ``orient``."""
        p, back = _as_np(trans)
        r, _ = _as_np(orient)
        v = finite_difference(p, self._dt(fps))
        return back(quat_rotate_inverse(rotvec_to_quat(r), v))

    def calc_lin_vel_world(self, trans: Any, fps: float | None = None) -> Any:
        """World-frame linear velocity (``lin_vel_orig``) [m/s], (T, 3)."""
        p, back = _as_np(trans)
        return back(finite_difference(p, self._dt(fps)))

    def calc_ang_vel(self, rot_vec: Any, fps: float | None = None, world: bool = False) -> Any:
        """Angular velocity [rad/s], (T, 3): body frame (``ang_vel``), or world with ``world=True``."""
        r, back = _as_np(rot_vec)
        q = rotvec_to_quat(r)
        w = angular_velocity_world(q, self._dt(fps))
        return back(w if world else quat_rotate_inverse(q, w))

    def calc_project_gravity(self, rot_vec: Any) -> Any:
        """Rᵀ·(0, 0, -1), (T, 3) (Known error A4)."""
        r, back = _as_np(rot_vec)
        return back(projected_gravity(rotvec_to_quat(r)))

    def calc_actions_vel(self, actions: Any, fps: float | None = None) -> Any:
        """d(actions)/dt [rad/s] (times fps, not divided; A3)."""
        a, back = _as_np(actions)
        return back(finite_difference(a, self._dt(fps)))

    def __call__(self, save_dict: dict[str, Any], filter_pose: bool = True, **_: Any) -> dict[str, Any]:
        """The spec's ``post_process(save_dict, filter_pose=True)``: a new dict with the derived keys.

        ``save_dict`` holds ``trans`` (T, 3), ``root_orient`` (T, 3) robot-base rotation vectors (already through
        :meth:`adjust_root_orient`), ``actions`` (T, N) and ``fps`` (the data's rate). Returns a shallow copy with
        ``actions`` filtered (``filter_pose``), ``actions_orig`` kept, ``trans`` low-passed once, the initial-pose
        normalisation applied, and ``lin_vel``, ``lin_vel_orig``, ``ang_vel``, ``ang_vel_world``, ``actions_vel``,
        ``project_gravity`` added. NaN gaps in the inputs are repaired or rejected (:func:`repair_nans`).
        """
        fps = float(save_dict.get("fps", self.fps))
        dt = 1.0 / fps
        out = dict(save_dict)
        gap = self.post_cfg.nan_max_gap_frames
        p, back_p = _as_np(save_dict["trans"])
        r, back_r = _as_np(save_dict["root_orient"])
        a, back_a = _as_np(save_dict["actions"])
        p, _ = repair_nans(p, gap, name="trans")
        a, _ = repair_nans(a, gap, name="actions")
        q = quat_normalize(rotvec_to_quat(repair_nans(r, gap, name="root_orient")[0]))
        out["actions_orig"] = back_a(a)
        if filter_pose:
            a, _ = filt(a, dt, self.cfg)
        p = lowpass(p, self.cfg.cutoff_hz, dt, self.cfg.order, pad=self.cfg.pad)
        qz, t_g = heading_transform(p[0], q[0])
        p, q, _ = apply_planar_transform(qz, t_g, p, q)
        v = finite_difference(p, dt)
        w = angular_velocity_world(q, dt)
        out.update(
            trans=back_p(p), root_orient=back_r(quat_to_rotvec(q)), actions=back_a(a),
            lin_vel=back_p(quat_rotate_inverse(q, v)), lin_vel_orig=back_p(v),
            ang_vel=back_p(quat_rotate_inverse(q, w)),
            ang_vel_world=back_p(w), actions_vel=back_a(finite_difference(a, dt)),
            project_gravity=back_p(projected_gravity(q)), fps=fps,
        )
        return out
