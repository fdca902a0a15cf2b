"""Frozen, self-validating containers passed between pipeline stages.

Shapes use the letters of :mod:`gbc_mj.conventions`. Every container checks shapes, finiteness, ``dt > 0`` and
unit quaternions in ``__post_init__``; new versions are made with ``dataclasses.replace``. Arrays are float64
numpy unless noted. The string-keyed GBC dict exists only in :mod:`gbc_mj.export.gbc`.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from gbc_mj import rowops
from gbc_mj.errors import InvalidMotion

_QUAT_TOL = 1e-3


# Arrays a container has already checked finite and made read-only: ``dataclasses.replace`` hands most arrays of
# a container on unchanged, and re-scanning them costs ~1 ms per clip. Keyed by identity, held weakly.
_CHECKED_FINITE: dict[int, weakref.ref[np.ndarray]] = {}


def _was_checked(a: np.ndarray) -> bool:
    ref = _CHECKED_FINITE.get(id(a))
    return ref is not None and ref() is a


def _mark_checked(a: np.ndarray) -> None:
    key = id(a)
    _CHECKED_FINITE[key] = weakref.ref(a, lambda _r, k=key: _CHECKED_FINITE.pop(k, None))


def _arr(name: str, x: Any, shape: tuple[int | None, ...], *, owner: str, finite: bool = True,
         dtype: Any = np.float64) -> np.ndarray:
    a = np.asarray(x, dtype=dtype)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape, strict=True)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise InvalidMotion(f"{owner}: {name} has shape {a.shape}, expected {want}")
    if a.flags.writeable or not _was_checked(a):
        _check_finite(name, a, owner, finite)
    return a


def _check_finite(name: str, a: np.ndarray, owner: str, finite: bool) -> None:
    if finite and a.dtype.kind == "f" and not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)) if a.ndim else []
        first = int(bad[0][0]) if len(bad) else 0
        raise InvalidMotion(f"{owner}: {name} has non-finite values (first at frame {first})")
    a.setflags(write=False)
    if finite and a.dtype.kind == "f":
        _mark_checked(a)


def _check_dt(dt: float, owner: str) -> float:
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise InvalidMotion(f"{owner}: dt must be a finite positive number of seconds, got {dt!r}")
    return float(dt)


def _check_unit_quat(name: str, q: np.ndarray, owner: str) -> None:
    err = np.abs(rowops.norm(q) - 1.0)
    if err.size and err.max() > _QUAT_TOL:
        raise InvalidMotion(f"{owner}: {name} is not unit length (max |‖q‖-1| = {err.max():.3g})")


@dataclass(frozen=True)
class SourceSkeleton:
    """How a motion file's skeleton was read: what was detected (or given) on load.

    Attributes:
        skeleton: the naming convention ("cmu", "asf", "mixamo", ..., "generic") or the body model ("smplh").
        mapping: (SMPL joint name, source joint name) pairs, SMPL order.
        up_axis: the file's up axis ("y", "z", "-y", ...), turned onto the world's +Z.
        forward_axis: the direction the body faces in the file's rest pose, same labels.
        unit_scale_m: metres per file length unit.
        height_m: estimated standing height of the body [m].
        floor_offset_m: height of the detected floor in the file's frame [m], subtracted on load.
        warnings: what could not be mapped or was inferred.
    """

    skeleton: str
    mapping: tuple[tuple[str, str], ...]
    up_axis: str
    forward_axis: str
    unit_scale_m: float
    height_m: float
    floor_offset_m: float
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("unit_scale_m", "height_m", "floor_offset_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InvalidMotion(f"SourceSkeleton: {name} must be a finite number, got {v!r}")
        if self.unit_scale_m <= 0:
            raise InvalidMotion(f"SourceSkeleton: unit_scale_m must be positive, got {self.unit_scale_m!r}")
        object.__setattr__(self, "mapping", tuple((str(a), str(b)) for a, b in self.mapping))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    def as_dict(self) -> dict[str, Any]:
        """The ``motion info --json`` / clip-report form."""
        return {"skeleton": self.skeleton, "mapping": dict(self.mapping), "up_axis": self.up_axis,
                "forward_axis": self.forward_axis, "unit_scale_m": float(self.unit_scale_m),
                "height_m": float(self.height_m), "floor_offset_m": float(self.floor_offset_m),
                "warnings": list(self.warnings)}


@dataclass(frozen=True)
class HumanMotion:
    """One human clip on a uniform time grid, SMPL layout, AMASS world (Z up).

    Attributes:
        root_orient_aa: (T, 3) pelvis orientation, axis-angle [rad], SMPL body frame -> world.
        pose_body_aa: (T, 21, 3) local joint rotations of body joints 1..21, axis-angle [rad].
        trans_w: (T, 3) root translation [m] (SMPL ``trans``: pelvis = rest pelvis offset + trans).
        dt: frame period [s].
        source_fps: rate of the source file [Hz] before resampling.
        source_path: the file it came from ("" for generated clips).
        pose_hand_aa: (T, 30, 3) hand joint rotations, or None.
        betas: (S,) shape coefficients, or None.
        gender: "male" / "female" / "neutral" or None.
        rest_joints_smpl: (22, 3) rest joint positions [m] in the SMPL body frame for this clip's own skeleton
            (BVH input carries its bone lengths here), or None to use the configured skeleton.
        problems: human-readable notes of repairs made on load (e.g. interpolated NaN frames).
        source_skeleton: what was detected about the file's skeleton (BVH: joints, axes, unit, floor), or None.
    """

    root_orient_aa: np.ndarray
    pose_body_aa: np.ndarray
    trans_w: np.ndarray
    dt: float
    source_fps: float
    source_path: str = ""
    pose_hand_aa: np.ndarray | None = None
    betas: np.ndarray | None = None
    gender: str | None = None
    rest_joints_smpl: np.ndarray | None = None
    problems: tuple[str, ...] = ()
    source_skeleton: SourceSkeleton | None = None

    def __post_init__(self) -> None:
        own = f"HumanMotion({self.source_path or '<generated>'})"
        set_ = object.__setattr__
        set_(self, "dt", _check_dt(self.dt, own))
        ro = _arr("root_orient_aa", self.root_orient_aa, (None, 3), owner=own)
        t = ro.shape[0]
        if t < 2:
            raise InvalidMotion(f"{own}: needs at least 2 frames, got {t}")
        set_(self, "root_orient_aa", ro)
        set_(self, "pose_body_aa", _arr("pose_body_aa", self.pose_body_aa, (t, 21, 3), owner=own))
        set_(self, "trans_w", _arr("trans_w", self.trans_w, (t, 3), owner=own))
        if self.pose_hand_aa is not None:
            set_(self, "pose_hand_aa", _arr("pose_hand_aa", self.pose_hand_aa, (t, 30, 3), owner=own))
        if self.betas is not None:
            set_(self, "betas", _arr("betas", self.betas, (None,), owner=own))
        if self.rest_joints_smpl is not None:
            set_(self, "rest_joints_smpl", _arr("rest_joints_smpl", self.rest_joints_smpl, (22, 3), owner=own))
        if not (math.isfinite(self.source_fps) and self.source_fps > 0):
            raise InvalidMotion(f"{own}: source_fps must be positive, got {self.source_fps!r}")
        set_(self, "problems", tuple(self.problems))

    @property
    def num_frames(self) -> int:
        return int(self.trans_w.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.dt

    @property
    def duration_s(self) -> float:
        return (self.num_frames - 1) * self.dt

    @property
    def poses66(self) -> np.ndarray:
        """(T, 66) root + body axis-angle, the GBC ``poses`` layout."""
        t = self.num_frames
        return np.concatenate((self.root_orient_aa, self.pose_body_aa.reshape(t, 63)), axis=1)


@dataclass(frozen=True)
class HumanContacts:
    """Stance labels of the human source clip, per robot foot (left, right), at the robot's size.

    Made once per clip from the :class:`HumanMotion` (:func:`gbc_mj.post.human_contacts.human_contacts`) and
    consumed by the contact fix, which needs nothing else of the human clip.

    Attributes:
        heel: (T, F) bool, the SMPL ankle (heel side) point of the foot is in stance.
        toe: (T, F) bool, the toe point is in stance.
        foot_pitch_rad: (T, F) the foot's pitch change from the rest pose [rad], > 0 toes up.
        scale: the human -> robot scale the speeds and heights were measured at [-].
    """

    heel: np.ndarray
    toe: np.ndarray
    foot_pitch_rad: np.ndarray
    scale: float

    def __post_init__(self) -> None:
        own = "HumanContacts"
        heel = _arr("heel", self.heel, (None, None), owner=own, dtype=bool)
        object.__setattr__(self, "heel", heel)
        object.__setattr__(self, "toe", _arr("toe", self.toe, heel.shape, owner=own, dtype=bool))
        object.__setattr__(self, "foot_pitch_rad", _arr("foot_pitch_rad", self.foot_pitch_rad, heel.shape,
                                                        owner=own))
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise InvalidMotion(f"{own}: scale must be a positive number, got {self.scale!r}")

    @property
    def num_frames(self) -> int:
        return int(self.heel.shape[0])

    @property
    def stance(self) -> np.ndarray:
        """(T, F) bool: heel or toe in stance."""
        return self.heel | self.toe


@dataclass(frozen=True)
class RobotMotion:
    """A robot trajectory in the compiled model's qpos order, world frame, plus what post-processing adds.

    Derived quantities (velocities, gravity) are not stored: they are recomputed from these primaries by
    :mod:`gbc_mj.derivatives` wherever needed, so a mirrored or re-grounded motion can never carry stale
    derived keys.

    Attributes:
        robot: robot name.
        dof_names: (N,) joint names, compiled qpos order (free joint excluded).
        dt: frame period [s].
        joint_pos: (T, N) joint angles [rad] (``actions``), inside the joint limits.
        joint_pos_raw: (T, N) retargeter output before clamping and filtering (``actions_orig``).
        root_pos_w: (T, 3) root body position [m], world.
        root_quat_w: (T, 4) root orientation, body -> world, wxyz.
        human_pose_aa: (T, 66) the human pose the frame came from (``poses``), axis-angle [rad].
        foot_names: (F,) foot names (robot config order).
        foot_contact: (T, F) kinematic-rule contact flags, or None until computed.
        foot_contact_sim: (T, F) simulator contact flags, or None until replayed.
        foot_contact_human: (T, F) stance labels from the human source (heel or toe in stance), the constraint the
            contact fix planted the feet with, or None.
        cyclic_subseq: loop-closure span (start, end) in frames, or None.
        title: clip title (file stem). fpath: folder relative to the input root.
        source_fps: rate of the source file [Hz].
        keypoint_error_m: (T, K) retarget keypoint error per frame and mapped keypoint [m], or None.
        meta: free-form provenance (JSON-serialisable).
    """

    robot: str
    dof_names: tuple[str, ...]
    dt: float
    joint_pos: np.ndarray
    joint_pos_raw: np.ndarray
    root_pos_w: np.ndarray
    root_quat_w: np.ndarray
    human_pose_aa: np.ndarray
    foot_names: tuple[str, ...] = ()
    foot_contact: np.ndarray | None = None
    foot_contact_sim: np.ndarray | None = None
    foot_contact_human: np.ndarray | None = None
    cyclic_subseq: tuple[int, int] | None = None
    title: str = ""
    fpath: str = ""
    source_fps: float = 0.0
    keypoint_error_m: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        own = f"RobotMotion({self.title or '<untitled>'})"
        set_ = object.__setattr__
        set_(self, "dt", _check_dt(self.dt, own))
        set_(self, "dof_names", tuple(self.dof_names))
        set_(self, "foot_names", tuple(self.foot_names))
        n = len(self.dof_names)
        jp = _arr("joint_pos", self.joint_pos, (None, n), owner=own)
        t = jp.shape[0]
        if t < 2:
            raise InvalidMotion(f"{own}: needs at least 2 frames, got {t}")
        set_(self, "joint_pos", jp)
        set_(self, "joint_pos_raw", _arr("joint_pos_raw", self.joint_pos_raw, (t, n), owner=own))
        set_(self, "root_pos_w", _arr("root_pos_w", self.root_pos_w, (t, 3), owner=own))
        q = _arr("root_quat_w", self.root_quat_w, (t, 4), owner=own)
        _check_unit_quat("root_quat_w", q, own)
        set_(self, "root_quat_w", q)
        set_(self, "human_pose_aa", _arr("human_pose_aa", self.human_pose_aa, (t, 66), owner=own))
        f = len(self.foot_names)
        for name in ("foot_contact", "foot_contact_sim", "foot_contact_human"):
            v = getattr(self, name)
            if v is not None:
                set_(self, name, _arr(name, v, (t, f), owner=own, dtype=bool))
        if self.keypoint_error_m is not None:
            set_(self, "keypoint_error_m", _arr("keypoint_error_m", self.keypoint_error_m, (t, None), owner=own))
        if self.cyclic_subseq is not None:
            s, e = (int(v) for v in self.cyclic_subseq)
            if not 0 <= s < e < t:
                raise InvalidMotion(f"{own}: cyclic_subseq {self.cyclic_subseq} outside [0, {t})")
            set_(self, "cyclic_subseq", (s, e))

    @property
    def num_frames(self) -> int:
        return int(self.joint_pos.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.dt

    def replace(self, **changes: Any) -> RobotMotion:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class ReplayResult:
    """What kinematic replay in MuJoCo measured, per frame. Bodies are the model's bodies (0 = world).

    Attributes:
        qpos: (T, Q) the states replayed (after simulator grounding).
        body_pos_w: (T, B, 3), body_quat_w: (T, B, 4) body frames, world.
        foot_pos_w: (T, F, 3) foot site positions.
        foot_floor_dist: (T, F) min signed distance [m] of each foot's geoms to ``floor`` (negative = inside).
        foot_contact_sim: (T, F) in contact: foot_floor_dist <= contact tolerance.
        min_floor_dist: (T,) min signed distance of any robot geom to the floor [m].
        self_collision_depth: (T,) deepest penetration between non-adjacent robot geoms [m] (0 if none).
        com_pos_w: (T, 3) whole-robot centre of mass [m].
        contact_frame, contact_pos_w, contact_dist, contact_foot: robot-floor contact points, flattened over
            frames: (C,), (C, 3), (C,), (C,) with the foot index or -1 for a non-foot geom.
        root_z_offset_m: height shift applied by simulator grounding [m].
        dt: frame period [s].
        self_collision_pair: (T, 2) body ids of the deepest robot-robot pair, -1 if none; or None.
        qfrc_inverse: (T, V) inverse-dynamics generalized forces (no contacts), or None.
        joint_anchor_w, joint_axis_w: (T, J, 3) MuJoCo's ``xanchor`` / ``xaxis`` of every joint (world), or None.
    """

    qpos: np.ndarray
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray
    foot_pos_w: np.ndarray
    foot_floor_dist: np.ndarray
    foot_contact_sim: np.ndarray
    min_floor_dist: np.ndarray
    self_collision_depth: np.ndarray
    com_pos_w: np.ndarray
    contact_frame: np.ndarray
    contact_pos_w: np.ndarray
    contact_dist: np.ndarray
    contact_foot: np.ndarray
    root_z_offset_m: float
    dt: float
    self_collision_pair: np.ndarray | None = None
    qfrc_inverse: np.ndarray | None = None
    joint_anchor_w: np.ndarray | None = None
    joint_axis_w: np.ndarray | None = None

    def __post_init__(self) -> None:
        own = "ReplayResult"
        set_ = object.__setattr__
        set_(self, "dt", _check_dt(self.dt, own))
        qp = _arr("qpos", self.qpos, (None, None), owner=own)
        t = qp.shape[0]
        set_(self, "qpos", qp)
        bp = _arr("body_pos_w", self.body_pos_w, (t, None, 3), owner=own)
        b = bp.shape[1]
        set_(self, "body_pos_w", bp)
        set_(self, "body_quat_w", _arr("body_quat_w", self.body_quat_w, (t, b, 4), owner=own))
        fp = _arr("foot_pos_w", self.foot_pos_w, (t, None, 3), owner=own)
        f = fp.shape[1]
        set_(self, "foot_pos_w", fp)
        set_(self, "foot_floor_dist", _arr("foot_floor_dist", self.foot_floor_dist, (t, f), owner=own))
        set_(self, "foot_contact_sim", _arr("foot_contact_sim", self.foot_contact_sim, (t, f), owner=own,
                                            dtype=bool))
        set_(self, "min_floor_dist", _arr("min_floor_dist", self.min_floor_dist, (t,), owner=own))
        set_(self, "self_collision_depth", _arr("self_collision_depth", self.self_collision_depth, (t,),
                                                owner=own))
        set_(self, "com_pos_w", _arr("com_pos_w", self.com_pos_w, (t, 3), owner=own))
        cf = _arr("contact_frame", self.contact_frame, (None,), owner=own, dtype=np.int64)
        c = cf.shape[0]
        set_(self, "contact_frame", cf)
        set_(self, "contact_pos_w", _arr("contact_pos_w", self.contact_pos_w, (c, 3), owner=own))
        set_(self, "contact_dist", _arr("contact_dist", self.contact_dist, (c,), owner=own))
        set_(self, "contact_foot", _arr("contact_foot", self.contact_foot, (c,), owner=own, dtype=np.int64))
        if self.self_collision_pair is not None:
            set_(self, "self_collision_pair", _arr("self_collision_pair", self.self_collision_pair, (t, 2),
                                                   owner=own, dtype=np.int64))
        if self.qfrc_inverse is not None:
            set_(self, "qfrc_inverse", _arr("qfrc_inverse", self.qfrc_inverse, (t, None), owner=own))
        if (self.joint_anchor_w is None) != (self.joint_axis_w is None):
            raise InvalidMotion(f"{own}: joint_anchor_w and joint_axis_w come together (one is None)")
        if self.joint_anchor_w is not None:
            ja = _arr("joint_anchor_w", self.joint_anchor_w, (t, None, 3), owner=own)
            set_(self, "joint_anchor_w", ja)
            set_(self, "joint_axis_w", _arr("joint_axis_w", self.joint_axis_w, (t, ja.shape[1], 3), owner=own))

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])


@dataclass(frozen=True)
class CheckResult:
    """One feasibility check: the same fields as a check entry in ``TITLE.report.json``.

    ``value`` and ``threshold`` are in ``unit``; ``passed`` is the verdict (None: the check cannot apply to this
    robot or clip, ``reason`` says why; it counts as not passed); ``worst_frame`` the frame where the
    value is worst (None for clip-level values). ``details`` holds extra numbers, and names (``worst_joint``)
    as strings. ``reason`` says which criterion failed, with that criterion's own value and threshold, when
    it is not the headline ``value`` vs ``threshold`` (None: the headline one, or passed).
    """

    name: str
    value: float
    threshold: float
    passed: bool | None
    worst_frame: int | None
    unit: str
    details: dict[str, float | str] = field(default_factory=dict)
    reason: str | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "value": _json_float(self.value),
            "threshold": _json_float(self.threshold),
            "passed": None if self.passed is None else bool(self.passed),
            "worst_frame": None if self.worst_frame is None else int(self.worst_frame),
            "unit": self.unit,
        }
        if self.details:
            out["details"] = {k: v if isinstance(v, str) else _json_float(v) for k, v in self.details.items()}
        if self.reason is not None:
            out["reason"] = self.reason
        return out


def _json_float(v: float) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


Verdict = Literal["accepted", "rejected", "failed"]


@dataclass(frozen=True)
class ClipReport:
    """Everything that explains one clip's verdict; serialises to the contract's report schema."""

    clip: str
    verdict: Verdict
    reasons: tuple[str, ...]
    frames: int
    fps: float
    robot: str
    checks: dict[str, CheckResult] = field(default_factory=dict)
    retarget_method: str | None = None
    keypoint_error_cm: dict[str, float] | None = None  # mean, median, p95, max
    sim_vs_heuristic_agreement: float | None = None
    sim_vs_human_agreement: float | None = None  # simulator contacts vs the human-source stance labels
    final_keypoint_error_cm: dict[str, float] | None = None  # of the exported joints (after post and contact fix)
    timings_s: dict[str, float] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    # the dynamics correction: root_displacement_cm {"mean", "max"}, torque_ratio_before/after, ... (or None)
    dynamics: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.verdict not in ("accepted", "rejected", "failed"):
            raise ValueError(f"verdict must be accepted/rejected/failed, got {self.verdict!r}")
        object.__setattr__(self, "reasons", tuple(self.reasons))

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ClipReport:
        """Inverse of :meth:`to_json` (null numbers come back as nan)."""

        def num(v: Any) -> float:
            return float("nan") if v is None else float(v)

        checks = {
            k: CheckResult(k, num(v.get("value")), num(v.get("threshold")),
                           None if v.get("passed") is None else bool(v.get("passed")),
                           v.get("worst_frame"), str(v.get("unit", "")),
                           {dk: dv if isinstance(dv, str) else num(dv)
                            for dk, dv in (v.get("details") or {}).items()},
                           v.get("reason"))
            for k, v in (data.get("checks") or {}).items()
        }
        retarget = data.get("retarget") or {}
        kp = retarget.get("keypoint_error_cm")
        kpf = retarget.get("final_keypoint_error_cm")
        return cls(
            clip=data["clip"], verdict=data["verdict"], reasons=tuple(data.get("reasons", ())),
            frames=int(data.get("frames", 0)), fps=float(data.get("fps", 0.0)), robot=str(data.get("robot", "")),
            checks=checks, retarget_method=retarget.get("method"),
            keypoint_error_cm=None if kp is None else {k: num(v) for k, v in kp.items()},
            sim_vs_heuristic_agreement=(data.get("contacts") or {}).get("sim_vs_heuristic_agreement"),
            sim_vs_human_agreement=(data.get("contacts") or {}).get("sim_vs_human_agreement"),
            final_keypoint_error_cm=None if kpf is None else {k: num(v) for k, v in kpf.items()},
            timings_s=dict(data.get("timings_s") or {}), provenance=dict(data.get("provenance") or {}),
            dynamics=data.get("dynamics"),
        )

    def to_json(self) -> dict[str, Any]:
        kp = self.keypoint_error_cm
        return {
            "clip": self.clip,
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "frames": int(self.frames),
            "fps": float(self.fps),
            "robot": self.robot,
            "checks": {k: c.to_json() for k, c in self.checks.items()},
            "retarget": {
                "method": self.retarget_method,
                "keypoint_error_cm": None if kp is None else {k: _json_float(kp[k]) for k in
                                                             ("mean", "median", "p95", "max")},
                "final_keypoint_error_cm": None if self.final_keypoint_error_cm is None else {
                    k: _json_float(self.final_keypoint_error_cm[k]) for k in ("mean", "median", "p95", "max")},
            },
            "contacts": {"sim_vs_heuristic_agreement": None if self.sim_vs_heuristic_agreement is None
                         else _json_float(self.sim_vs_heuristic_agreement),
                         "sim_vs_human_agreement": None if self.sim_vs_human_agreement is None
                         else _json_float(self.sim_vs_human_agreement)},
            "timings_s": {k: round(float(v), 6) for k, v in self.timings_s.items()},
            "provenance": self.provenance,
            **({} if self.dynamics is None else {"dynamics": self.dynamics}),
        }
