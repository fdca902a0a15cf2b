"""The compiled robot (:class:`CompiledRobot`), its mirror rules, and geometry helpers of the compiler."""

from __future__ import annotations

import logging
import math
import re
import threading
import weakref
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, TypeVarTuple

import mujoco
import numpy as np

from gbc_mj.errors import CompileError, ConfigError
from gbc_mj.robot.spec import RobotSpec
from gbc_mj.transforms import quat_to_mat

_LOG = logging.getLogger(__name__)
_T = TypeVar("_T")
_Ts = TypeVarTuple("_Ts")

_MIRROR = np.diag([1.0, -1.0, 1.0])  # reflection through the sagittal (x-z) plane of the robot base frame
_DIST_MAX = 10.0  # [m] search radius of mj_geomDistance; any robot is smaller


def _ro(a: Any, dtype: Any = np.float64) -> np.ndarray:
    x = np.array(a, dtype=dtype)
    x.setflags(write=False)
    return x


@dataclass(frozen=True)
class MirrorRules:
    """Left/right mirroring of joint vectors: ``mirrored = sign * q[perm]``; feet: ``f[foot_perm]``."""

    perm: np.ndarray  # (N,) int
    sign: np.ndarray  # (N,) float, +1/-1
    foot_perm: np.ndarray  # (F,) int
    pairs: tuple[tuple[str, str], ...]  # (joint, partner) for every joint, self-pairs included

    def apply(self, joint_pos: np.ndarray) -> np.ndarray:
        """(..., N) -> (..., N) mirrored joint angles."""
        return self.sign * np.asarray(joint_pos)[..., self.perm]


_LR_WORD = re.compile(r"left|right|Left|Right|LEFT|RIGHT")
_WORD_SWAP = {
    "left": "right",
    "right": "left",
    "Left": "Right",
    "Right": "Left",
    "LEFT": "RIGHT",
    "RIGHT": "LEFT",
}
_LR_LETTER = re.compile(r"(?:(?<=^)|(?<=[_\-.]))([lLrR])(?=[_\-.]|$|(?<=[LR])[A-Z])")
_LETTER_SWAP = {"l": "r", "r": "l", "L": "R", "R": "L"}


def mirror_name(name: str, names: Sequence[str] | set[str]) -> str:
    """The left/right partner of ``name`` among ``names`` (``name`` itself on the centre line)."""
    pool = set(names)
    for cand in (
        _LR_WORD.sub(lambda m: _WORD_SWAP[m.group(0)], name),
        _LR_LETTER.sub(lambda m: _LETTER_SWAP[m.group(1)], name),
    ):
        if cand != name and cand in pool:
            return cand
    return name


def derive_mirror(
    model: mujoco.MjModel,
    joint_ids: Sequence[int],
    dof_names: Sequence[str],
    foot_names: Sequence[str],
    *,
    pair_overrides: Sequence[tuple[str, str]],
    sign_overrides: Mapping[str, int],
    where: str,
) -> MirrorRules:
    """Pairs from names, signs from joint axes in world at qpos0 (root at identity).

    A hinge with world axis ``a`` mirrored by M = diag(1, -1, 1) rotates about ``-M a`` (M is a reflection),
    so its partner's angle is ``round(dot(-M a, a_partner))`` times its own; a slide's is
    ``round(dot(M a, a_partner))``.
    """
    names = list(dof_names)
    idx = {n: i for i, n in enumerate(names)}
    partner = {n: mirror_name(n, idx) for n in names}
    for a, b in pair_overrides:
        for n in (a, b):
            if n not in idx:
                raise CompileError(
                    f"{where}: mirror pair names unknown joint '{n}' (joints: {', '.join(names)})"
                )
        partner[a], partner[b] = b, a
    for n in sign_overrides:
        if n not in idx:
            raise CompileError(f"{where}: mirror sign names unknown joint '{n}' (joints: {', '.join(names)})")
    perm = np.array([idx[partner[n]] for n in names], dtype=np.int64)
    if not np.array_equal(perm[perm], np.arange(len(names))):
        bad = [names[i] for i in range(len(names)) if perm[perm[i]] != i]
        raise CompileError(
            f"{where}: mirror pairs are not symmetric for {', '.join(bad)}; fix [mirror] pairs"
        )
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    axes = data.xaxis[np.asarray(joint_ids, dtype=np.int64)]
    sign = np.ones(len(names))
    for i, n in enumerate(names):
        if n in sign_overrides:
            sign[i] = float(sign_overrides[n])
            continue
        jt = model.jnt_type[joint_ids[i]]
        refl = -_MIRROR @ axes[i] if jt == mujoco.mjtJoint.mjJNT_HINGE else _MIRROR @ axes[i]
        s = float(refl @ axes[perm[i]])
        if abs(s) < 0.5:
            _LOG.warning(
                "%s: joint %s and mirror %s axes are not mirror images (dot %.2f); sign +1, "
                "override with [mirror] signs",
                where,
                n,
                names[perm[i]],
                s,
            )
            s = 1.0
        sign[i] = 1.0 if s > 0 else -1.0
    fidx = {n: i for i, n in enumerate(foot_names)}
    foot_perm = np.array([fidx[mirror_name(f, fidx)] for f in foot_names], dtype=np.int64)
    return MirrorRules(
        perm=_ro(perm, np.int64),
        sign=_ro(sign),
        foot_perm=_ro(foot_perm, np.int64),
        pairs=tuple((n, partner[n]) for n in names),
    )


def geom_floor_dist(
    model: mujoco.MjModel, data: mujoco.MjData, floor_id: int, geom_ids: Sequence[int]
) -> np.ndarray:
    """Signed distance [m] of each geom to the floor (negative = penetrating), kinematics already done."""
    fromto = np.zeros(6)
    return np.array(
        [mujoco.mj_geomDistance(model, data, floor_id, int(g), _DIST_MAX, fromto) for g in geom_ids]
    )


def is_collision_geom(model: mujoco.MjModel, g: int) -> bool:
    return bool(model.geom_contype[g] or model.geom_conaffinity[g])


def geom_local_points(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Points bounding geom ``g`` from below, in its body frame: box corners, sphere/capsule/cylinder extremes,
    mesh vertices."""
    gt, size = int(model.geom_type[g]), np.asarray(model.geom_size[g], dtype=np.float64)
    T = mujoco.mjtGeom
    if gt == T.mjGEOM_BOX:
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
    elif gt == T.mjGEOM_SPHERE:
        local = np.vstack((np.eye(3), -np.eye(3))) * size[0]
    elif gt in (T.mjGEOM_CAPSULE, T.mjGEOM_CYLINDER):
        ring = np.array([[math.cos(a), math.sin(a), 0.0] for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)])
        ends = [e * size[1] for e in (-1.0, 1.0)]
        local = np.vstack([ring * size[0] + [0, 0, e] for e in ends])
        if gt == T.mjGEOM_CAPSULE:
            local = np.vstack((local, [[0, 0, e + math.copysign(size[0], e)] for e in ends]))
    elif gt == T.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        a, n = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        local = np.asarray(model.mesh_vert[a:a + n], dtype=np.float64)
    else:
        raise ConfigError(f"foot geom {g} has unsupported type {gt}; valid: box, sphere, capsule, "
                          "cylinder, mesh")
    return np.asarray(model.geom_pos[g]) + local @ quat_to_mat(np.asarray(model.geom_quat[g], dtype=np.float64)).T


class Derived:
    """Everything computed once from one :class:`CompiledRobot` and kept for its lifetime.

    The stages' per-robot data (the torch FK, the network and shape fits, leg chains, polish and collision plans,
    replay models and layouts, recording geometry) is built on first use by the stage's own builder and held
    here, on the robot it belongs to: ``robot.derived.get(build, *key)`` returns ``build(robot, *key)``, made
    once per ``(build, *key)``. Two robots, or a robot and its recompiled twin, never share an entry, and
    nothing outlives its robot (the holder refers to it weakly, so a dropped robot and its entries are freed at
    once, not by the cycle collector). This module imports no stage: the builders are passed in. Thread-safe
    (replay threads share the robot); a builder may ask for other entries. A pickled or copied robot starts
    with an empty holder (entries are rebuilt on use; tensors, MjModel copies and locks are not carried over).
    """

    def __init__(self, robot: CompiledRobot) -> None:
        self._robot = weakref.ref(robot)
        self._items: dict[tuple[Hashable, ...], Any] = {}
        self._lock = threading.RLock()

    def get(self, build: Callable[[CompiledRobot, *_Ts], _T], *key: *_Ts) -> _T:
        """``build(robot, *key)``, built on the first call for this ``(build, *key)`` (``key`` hashable)."""
        k = (build, *key)
        try:
            return self._items[k]
        except KeyError:
            pass
        with self._lock:
            if k not in self._items:
                robot = self._robot()
                if robot is None:  # pragma: no cover - a holder is reached only through its robot
                    raise ReferenceError("Derived: its robot is gone")
                self._items[k] = build(robot, *key)
            return self._items[k]

    def __len__(self) -> int:
        return len(self._items)


@dataclass(frozen=True)
class CompiledRobot:
    """A robot compiled for replay (docs/interfaces.md); ``model`` is shared read-only (own MjData each)."""

    spec: RobotSpec
    name: str
    model: mujoco.MjModel
    mjcf_path: Path
    model_hash: str
    dof_names: tuple[str, ...]
    qpos_adr: np.ndarray  # (N,)
    dof_adr: np.ndarray  # (N,)
    joint_limits: np.ndarray  # (N, 2) [rad] or [m]
    velocity_limits: np.ndarray  # (N,) [rad/s], nan = unknown
    effort_limits: np.ndarray  # (N,) [N m], nan = unknown
    foot_names: tuple[str, ...]
    foot_site_ids: np.ndarray  # (F,)
    foot_geom_ids: tuple[tuple[int, ...], ...]
    floor_geom_id: int
    root_body_id: int
    root_joint_id: int
    mass_kg: float
    standing_root_height_m: float
    default_joint_pos: np.ndarray  # (N,)
    default_qpos: np.ndarray  # (Q,)
    mirror: MirrorRules
    mapping_body_ids: np.ndarray  # (K,)
    mapping_offsets: np.ndarray  # (K, 3)
    mapping_weights: np.ndarray  # (K,)
    mapping_human_idx: np.ndarray  # (K,)
    joint_ids: np.ndarray  # (N,) model joint ids of the dofs
    derived: Derived = field(init=False, repr=False, compare=False)  # per-robot data of the stages

    def __post_init__(self) -> None:
        object.__setattr__(self, "derived", Derived(self))

    def __getstate__(self) -> dict[str, Any]:
        """Pickle / deepcopy state: the fields, without the derived data (rebuilt on use by the copy)."""
        return {k: v for k, v in self.__dict__.items() if k != "derived"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        object.__setattr__(self, "derived", Derived(self))

    @property
    def num_dofs(self) -> int:
        return len(self.dof_names)

    @property
    def root_qpos_adr(self) -> int:
        return int(self.model.jnt_qposadr[self.root_joint_id])

    def info_json(self) -> dict[str, Any]:
        """The ``robot info --json`` document (shared/spec/cli-contract.md keys, plus a few extras)."""

        def num(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "name": self.name,
            "mjcf": str(self.mjcf_path) if self.mjcf_path else None,
            "nq": int(self.model.nq),
            "nv": int(self.model.nv),
            "dof_names": list(self.dof_names),
            "joint_limits": {
                n: [num(lo), num(hi)] for n, (lo, hi) in zip(self.dof_names, self.joint_limits, strict=True)
            },
            "velocity_limits": {n: num(v) for n, v in zip(self.dof_names, self.velocity_limits, strict=True)},
            "effort_limits": {n: num(v) for n, v in zip(self.dof_names, self.effort_limits, strict=True)},
            "feet": list(self.foot_names),
            "mass_kg": float(self.mass_kg),
            "standing_root_height_m": float(self.standing_root_height_m),
            "source": str(self.spec.source),
            "root_body": self.spec.root_body,
            "nbody": int(self.model.nbody),
            "model_hash": self.model_hash,
        }

    def qpos_from(self, root_pos_w: np.ndarray, root_quat_w: np.ndarray, joint_pos: np.ndarray) -> np.ndarray:
        """Full qpos rows from the root pose and joint angles.

        Args:
            root_pos_w: (T, 3) root body position [m].
            root_quat_w: (T, 4) root orientation wxyz.
            joint_pos: (T, N) joint angles in ``dof_names`` order.

        Returns:
            (T, Q) qpos (other qpos entries from the model's qpos0).
        """
        rp = np.asarray(root_pos_w, dtype=np.float64)
        rq = np.asarray(root_quat_w, dtype=np.float64)
        jp = np.asarray(joint_pos, dtype=np.float64)
        single = jp.ndim == 1
        rp, rq, jp = np.atleast_2d(rp), np.atleast_2d(rq), np.atleast_2d(jp)
        if (
            rp.shape[1:] != (3,)
            or rq.shape[1:] != (4,)
            or jp.shape[1:] != (self.num_dofs,)
            or not (rp.shape[0] == rq.shape[0] == jp.shape[0])
        ):
            raise ValueError(
                f"qpos_from: shapes {rp.shape}, {rq.shape}, {jp.shape}; expected (T, 3), (T, 4), "
                f"(T, {self.num_dofs})"
            )
        q = np.tile(self.model.qpos0, (jp.shape[0], 1))
        a = self.root_qpos_adr
        q[:, a : a + 3] = rp
        q[:, a + 3 : a + 7] = rq
        q[:, self.qpos_adr] = jp
        return q[0] if single else q
