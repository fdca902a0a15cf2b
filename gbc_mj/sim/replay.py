"""Kinematic replay of a robot motion in MuJoCo: contacts and foot geometry come from the simulator itself.

Per frame the loop only writes ``qpos``, runs ``mj_kinematics`` + ``mj_collision`` and copies body poses and the
raw contact list into preallocated arrays; all geometry (foot-floor distances, CoM, contact classification) is
evaluated afterwards in bulk (:mod:`gbc_mj.sim.contacts`). MuJoCo releases the GIL inside its calls, so frame
chunks and clips run in parallel threads, one ``MjData`` each.

Simulator grounding: a first kinematics-only pass gives each foot's sole distance to the floor; stance frames
(slow feet) go into :func:`gbc_mj.post.ground.robust_ground_offset`; the root is shifted by minus that offset and
the final pass (kinematics + collision) runs on the shifted states.
"""

from __future__ import annotations

import copy
import ctypes
import logging
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.post.derivatives import finite_difference
from gbc_mj.sim import contacts as _c
from gbc_mj.transforms import quat_rotate
from gbc_mj.types import ReplayResult, RobotMotion

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplayConfig:
    """Settings of :func:`replay`.

    Attributes:
        contact_tol_m: a foot (or any geom) is in simulator contact when its floor distance is <= this [m].
        geom_margin_m: collision margin given to the floor so that near-contacts (dist > 0) are reported too [m].
        grounding: shift the root height so stance-phase soles rest on the floor before the final pass.
        stance_speed_mps: a foot counts as stance for grounding when its horizontal speed is below this [m/s].
        stance_band_m: ... and its sole is within this of the clip's lowest sole height [m].
        threads: worker threads for one clip (frame chunks); results are identical for any count.
        ground_search_m: extra floor margin of the single collision pass so grounding can lower the clip by up
            to this much without a second pass [m].
        dynamics: fill ``ReplayResult.qfrc_inverse`` (inverse dynamics from finite-difference qvel/qacc).
    """

    contact_tol_m: float = 0.01  # feasibility-metrics §3/§4: simulator contact = signed distance <= 0.01 m
    geom_margin_m: float = 0.05  # feasibility-metrics §2: a nonzero margin reports near-contacts; >= contact_tol_m
    grounding: bool = True
    stance_speed_mps: float = 0.3  # gbc-converter-spec A8: contact speed threshold 0.3-0.5 m/s (fps-independent)
    stance_band_m: float = 0.05  # ProtoMotions/PBHC use 0.10-0.15 m foot heights; half keeps swing feet out
    threads: int = 1
    ground_search_m: float = 0.10  # grounding shifts up to this far down reuse the first collision pass
    dynamics: bool = True  # also run RNE in the loop -> ReplayResult.qfrc_inverse (== mj_inverse, no contacts)

    def __post_init__(self) -> None:
        if not self.contact_tol_m >= 0:
            raise ConfigError(f"ReplayConfig.contact_tol_m must be >= 0 [m], got {self.contact_tol_m}")
        if not self.geom_margin_m >= self.contact_tol_m:
            raise ConfigError(f"ReplayConfig.geom_margin_m ({self.geom_margin_m}) must be >= contact_tol_m "
                              f"({self.contact_tol_m}) so every contact within tolerance is reported")
        if int(self.threads) < 1:
            raise ConfigError(f"ReplayConfig.threads must be >= 1, got {self.threads}")


_MODEL_LOCK = threading.Lock()
_MODEL_CACHE: dict[tuple[int, float], tuple[mujoco.MjModel, mujoco.MjModel]] = {}


def replay_model(model: mujoco.MjModel, floor_geom_id: int, margin_m: float) -> mujoco.MjModel:
    """A private copy of ``model`` with the floor's collision margin set (the shared model stays untouched)."""
    key = (id(model), float(margin_m))
    with _MODEL_LOCK:
        hit = _MODEL_CACHE.get(key)
        if hit is not None and hit[0] is model:
            return hit[1]
        m = copy.copy(model)
        m.geom_margin[floor_geom_id] = margin_m
        _MODEL_CACHE[key] = (model, m)
        return m


def motion_joint_order(robot: Any, motion: RobotMotion) -> np.ndarray:
    """(N,) column of each robot dof (robot qpos order) in ``motion.joint_pos``, matched by name.

    Raises:
        InvalidMotion: the motion lacks a joint of the robot.
    """
    index = {n: i for i, n in enumerate(motion.dof_names)}
    missing = [n for n in robot.dof_names if n not in index]
    if missing:
        raise InvalidMotion(f"motion {motion.title!r} lacks joints of robot {robot.name!r}: {missing}; "
                            f"it has {list(motion.dof_names)}")
    return np.array([index[n] for n in robot.dof_names], dtype=np.int64)


def motion_qpos(robot: Any, motion: RobotMotion) -> np.ndarray:
    """(T, Q) qpos of a motion: root from ``root_pos_w``/``root_quat_w``, joints mapped by dof name.

    Raises:
        InvalidMotion: the motion lacks a joint of the robot.
    """
    joints = motion.joint_pos[:, motion_joint_order(robot, motion)]
    return np.asarray(robot.qpos_from(motion.root_pos_w, motion.root_quat_w, joints), dtype=np.float64)


def _chunks(t: int, n: int) -> list[tuple[int, int]]:
    edges = np.linspace(0, t, max(1, min(n, t)) + 1).astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


_CONTACT_CAP = 512  # contacts per frame readable through the persistent view; more falls back to data.contact


def _contact_view(data: mujoco.MjData, cap: int) -> tuple[np.ndarray, np.dtype, int]:
    """A persistent byte view of MjData's contact buffer, the structured dtype of its records (fields dist, pos,
    geom) and its address.

    MuJoCo writes contacts at the start of the (fixed) arena on every ``mj_collision``, so one view made here
    reads each frame's contacts with a single byte copy instead of several per-field array constructions.
    """
    data.ncon = cap
    con = data.contact
    addr = int(con.dist.__array_interface__["data"][0])
    item = int(con.dist.strides[0])
    offs = [int(getattr(con, f).__array_interface__["data"][0]) - addr for f in ("dist", "pos", "geom")]
    dtype = np.dtype({"names": ["dist", "pos", "geom"], "formats": ["<f8", ("<f8", (3,)), ("<i4", (2,))],
                      "offsets": offs, "itemsize": item})
    raw = np.frombuffer((ctypes.c_uint8 * (cap * item)).from_address(addr), dtype=np.uint8)
    data.ncon = 0
    return raw, dtype, addr


@dataclass
class _Pass:
    """Per-frame outputs of the replay loop, preallocated for the whole clip."""

    body_pos: np.ndarray
    body_quat: np.ndarray
    body_ipos: np.ndarray
    ncon: np.ndarray
    rne: np.ndarray | None


def _collision_pass(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray | None, qacc: np.ndarray | None,
                    out: _Pass, lo: int, hi: int) -> np.ndarray:
    """Frames [lo, hi): kinematics + collision (+ RNE when qvel/qacc are given); returns the raw contacts."""
    data = mujoco.MjData(model)
    cap = min(_CONTACT_CAP, max(1, int(data.narena) // 4 // 608))
    view, dtype, addr = _contact_view(data, cap)
    item = dtype.itemsize
    q, v, a, xpos, xquat, xipos = data.qpos, data.qvel, data.qacc, data.xpos, data.xquat, data.xipos
    kin, col = mujoco.mj_kinematics, mujoco.mj_collision
    compos, comvel, rne = mujoco.mj_comPos, mujoco.mj_comVel, mujoco.mj_rne
    bp, bq, bi, nco, frc = out.body_pos, out.body_quat, out.body_ipos, out.ncon, out.rne
    dyn = frc is not None and qvel is not None and qacc is not None
    res = np.zeros(model.nv)
    chunks: list[bytes] = []
    for t in range(lo, hi):
        q[:] = qpos[t]
        kin(model, data)
        col(model, data)
        bp[t] = xpos
        bq[t] = xquat
        bi[t] = xipos
        nc = data.ncon
        if nc:
            nco[t] = nc
            chunks.append(view[:nc * item].tobytes() if nc <= cap else _slow_contacts(data, dtype))
        if dyn:
            v[:] = qvel[t]
            a[:] = qacc[t]
            compos(model, data)
            comvel(model, data)
            rne(model, data, 1, res)
            frc[t] = res
    if data.ncon and int(data.contact.dist.__array_interface__["data"][0]) != addr:
        raise RuntimeError("MuJoCo contact buffer moved during replay")  # never seen; guards the view above
    return np.frombuffer(b"".join(chunks), dtype=dtype).copy() if chunks else np.zeros(0, dtype=dtype)


def _slow_contacts(data: mujoco.MjData, dtype: np.dtype) -> bytes:
    con = data.contact
    out = np.zeros(data.ncon, dtype=dtype)
    out["dist"], out["pos"], out["geom"] = con.dist, con.pos, con.geom
    return out.tobytes()


def _run_chunks(fn: Any, spans: list[tuple[int, int]], threads: int, *args: Any) -> list[Any]:
    if threads <= 1 or len(spans) <= 1:
        return [fn(*args, lo, hi) for lo, hi in spans]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(lambda s: fn(*args, *s), spans))


def _subtree_bodies(model: mujoco.MjModel, root_body_id: int) -> np.ndarray:
    anc = np.arange(model.nbody)
    in_tree = anc == root_body_id
    for _ in range(model.nbody):  # walk each body up towards the world
        anc = model.body_parentid[anc]
        in_tree |= anc == root_body_id
    return np.flatnonzero(in_tree)


def _foot_floor_distance(robot: Any, model: mujoco.MjModel, floor: _c.FloorFrame, body_pos: np.ndarray,
                         body_quat: np.ndarray) -> np.ndarray:
    cols = []
    for geoms in robot.foot_geom_ids:
        d = _c.geom_floor_distance(model, np.asarray(geoms, dtype=np.int64), body_pos, body_quat, floor)
        cols.append(d.min(axis=1))
    return np.stack(cols, axis=1)


def grounding_offset(foot_dist: np.ndarray, foot_pos_w: np.ndarray, dt: float, cfg: ReplayConfig) -> float:
    """Root height shift [m] (added to root z) so stance-phase soles rest on the floor.

    Stance = horizontal foot speed below ``cfg.stance_speed_mps`` and the sole within ``cfg.stance_band_m`` of
    the clip's low (5th percentile) sole height; the level is
    :func:`gbc_mj.post.ground.robust_ground_offset` of those samples.

    Args:
        foot_dist: (T, F) sole-floor distances [m] before grounding. foot_pos_w: (T, F, 3) foot sites [m].
    """
    from gbc_mj.post.ground import robust_ground_offset

    speed = np.linalg.norm(finite_difference(foot_pos_w[..., :2], dt), axis=-1)
    stance = (speed < cfg.stance_speed_mps) & (foot_dist <= np.percentile(foot_dist, 5.0) + cfg.stance_band_m)
    return -float(robust_ground_offset(foot_dist, stance))


def replay(robot: Any, motion: RobotMotion, cfg: ReplayConfig | None = None) -> ReplayResult:
    """Replay a motion kinematically in MuJoCo and measure contacts, foot distances, CoM and self-collision.

    Args:
        robot: a :class:`gbc_mj.sim.compile.CompiledRobot`.
        motion: the trajectory (joints mapped to the robot by dof name).
        cfg: replay settings (defaults: :class:`ReplayConfig`).

    Returns:
        A :class:`ReplayResult` on the grounded states (``root_z_offset_m`` = the shift applied).

    Raises:
        InvalidMotion: the motion lacks robot joints.
    """
    cfg = cfg or ReplayConfig()
    return replay_qpos(robot, motion_qpos(robot, motion), motion.dt, cfg)


def replay_qpos(robot: Any, qpos: np.ndarray, dt: float, cfg: ReplayConfig | None = None) -> ReplayResult:
    """:func:`replay` on a (T, Q) qpos array directly.

    One pass of kinematics + collision runs with the floor margin widened by ``cfg.ground_search_m``; grounding
    is then a rigid vertical shift of everything measured (exact for a horizontal floor). Only when the clip
    must be lowered by more than ``ground_search_m`` is the pass re-run on the shifted states.
    """
    cfg = cfg or ReplayConfig()
    qpos = np.array(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != robot.model.nq or qpos.shape[0] < 1:
        raise InvalidMotion(f"replay: qpos has shape {qpos.shape}, expected (T, {robot.model.nq})")
    t = qpos.shape[0]
    floor = _c.floor_frame(robot.model, robot.floor_geom_id)
    search = cfg.ground_search_m if cfg.grounding else 0.0
    if cfg.grounding and abs(float(floor.normal_w[2])) < 1.0 - 1e-9:
        raise ConfigError("replay: simulator grounding needs a horizontal floor (normal +z)")
    qvel = qacc = None
    if cfg.dynamics and _rne_is_inverse(robot.model):
        from gbc_mj.sim.dynamics import qacc_from_qvel, qvel_from_qpos

        qvel = qvel_from_qpos(robot.model, qpos, dt)
        qacc = qacc_from_qvel(qvel, dt)
    out, raw = _replay_pass(robot, qpos, qvel, qacc, cfg.geom_margin_m + search, cfg.threads)
    foot_dist = _foot_floor_distance(robot, robot.model, floor, out.body_pos, out.body_quat)
    offset = 0.0
    if cfg.grounding:
        site_ids = np.asarray(robot.foot_site_ids, dtype=np.int64)
        foot_pos = _site_positions(robot.model, site_ids, out.body_pos, out.body_quat)
        offset = grounding_offset(foot_dist, foot_pos, dt, cfg)
        qpos[:, 2] += offset
        if offset < -search:
            out, raw = _replay_pass(robot, qpos, qvel, qacc, cfg.geom_margin_m, cfg.threads)
            foot_dist = _foot_floor_distance(robot, robot.model, floor, out.body_pos, out.body_quat)
        else:
            out.body_pos[:, 1:, 2] += offset
            out.body_ipos[:, 1:, 2] += offset
            foot_dist = foot_dist + offset
            raw = _shift_contacts(raw, robot.floor_geom_id, offset)
    frame = np.repeat(np.arange(t), out.ncon)
    keep = (raw["dist"] <= cfg.geom_margin_m) | ~(raw["geom"] == robot.floor_geom_id).any(axis=1)
    raw, frame = raw[keep], frame[keep]
    split = _c.split_contacts(robot.model, robot.floor_geom_id, t, frame, raw["geom"].astype(np.int64),
                              raw["dist"].astype(np.float64), raw["pos"].astype(np.float64))
    geom_foot = np.full(robot.model.ngeom, -1, dtype=np.int64)
    for f, geoms in enumerate(robot.foot_geom_ids):
        geom_foot[list(geoms)] = f
    model = robot.model
    min_floor = _min_floor_distance(robot, model, floor, out.body_pos, out.body_quat, foot_dist, split, cfg)
    sel = _subtree_bodies(model, robot.root_body_id)
    mass = model.body_mass[sel]
    com = np.einsum("tbi,b->ti", out.body_ipos[:, sel], mass) / mass.sum()
    site_ids = np.asarray(robot.foot_site_ids, dtype=np.int64)
    qfrc = None
    if out.rne is not None and qvel is not None and qacc is not None:
        from gbc_mj.sim.dynamics import rne_to_inverse

        qfrc = rne_to_inverse(model, qpos, qvel, qacc, out.rne)
    return ReplayResult(
        qpos=qpos, body_pos_w=out.body_pos, body_quat_w=out.body_quat,
        foot_pos_w=_site_positions(model, site_ids, out.body_pos, out.body_quat),
        foot_floor_dist=foot_dist, foot_contact_sim=foot_dist <= cfg.contact_tol_m, min_floor_dist=min_floor,
        self_collision_depth=split.self_depth, com_pos_w=com,
        contact_frame=split.floor_frame, contact_pos_w=split.floor_pos_w, contact_dist=split.floor_dist,
        contact_foot=geom_foot[split.floor_geom], root_z_offset_m=offset, dt=dt,
        self_collision_pair=split.self_pair, qfrc_inverse=qfrc)


def _rne_is_inverse(model: mujoco.MjModel) -> bool:
    """True when RNE + armature/damping/stiffness terms reproduce ``mj_inverse`` without contacts (no tendons,
    gravity compensation, fluid forces or flex passive forces)."""
    return (model.ntendon == 0 and not np.any(model.body_gravcomp) and model.opt.density == 0
            and model.opt.viscosity == 0 and model.nflex == 0)


def _replay_pass(robot: Any, qpos: np.ndarray, qvel: np.ndarray | None, qacc: np.ndarray | None,
                 margin_m: float, threads: int) -> tuple[_Pass, np.ndarray]:
    model = replay_model(robot.model, robot.floor_geom_id, margin_m)
    t, nb = qpos.shape[0], model.nbody
    out = _Pass(np.empty((t, nb, 3)), np.empty((t, nb, 4)), np.empty((t, nb, 3)), np.zeros(t, dtype=np.int64),
                np.empty((t, model.nv)) if qvel is not None else None)
    spans = _chunks(t, int(threads) if t >= 64 * int(threads) else 1)
    parts = _run_chunks(_collision_pass, spans, threads, model, qpos, qvel, qacc, out)
    return out, np.concatenate(parts)


def _shift_contacts(raw: np.ndarray, floor_geom_id: int, dz: float) -> np.ndarray:
    """Contacts after a rigid vertical robot shift by dz: floor gaps grow by dz, floor contact points (midpoints
    between the surfaces) move dz/2, robot-robot contact points move dz."""
    raw = raw.copy()
    is_floor = (raw["geom"] == floor_geom_id).any(axis=1)
    raw["dist"][is_floor] += dz
    raw["pos"][:, 2] += np.where(is_floor, 0.5 * dz, dz)
    return raw


def _site_positions(model: mujoco.MjModel, site_ids: np.ndarray, body_pos: np.ndarray,
                    body_quat: np.ndarray) -> np.ndarray:
    bid = model.site_bodyid[site_ids]
    return body_pos[:, bid] + quat_rotate(body_quat[:, bid], np.broadcast_to(model.site_pos[site_ids],
                                                                              body_pos[:, bid].shape))


def _min_floor_distance(robot: Any, model: mujoco.MjModel, floor: _c.FloorFrame, body_pos: np.ndarray,
                        body_quat: np.ndarray, foot_dist: np.ndarray, split: _c.ContactSplit,
                        cfg: ReplayConfig) -> np.ndarray:
    """(T,) lowest robot geom vs floor: exact from the contacts within the margin, else bounded.

    When a frame has no floor contact within the margin, every geom is farther than the margin; the value is
    then the lowest foot distance or, for the other geoms, their box lower bound clipped at the margin.
    """
    t = body_pos.shape[0]
    from_contacts = _c.per_frame_min(t, split.floor_frame, split.floor_dist)
    out = np.minimum(from_contacts, foot_dist.min(axis=1))
    missing = ~np.isfinite(from_contacts)
    if missing.any():
        feet = {g for gs in robot.foot_geom_ids for g in gs}
        others = np.array([g for g in _c.floor_colliding_geoms(model, robot.floor_geom_id) if g not in feet],
                          dtype=np.int64)
        if others.size:
            lb = _c.geom_floor_lower_bound(model, others, body_pos[missing], body_quat[missing], floor)
            out[missing] = np.minimum(out[missing], np.maximum(lb.min(axis=1), cfg.geom_margin_m))
    return out


def replay_many(robot: Any, motions: Sequence[RobotMotion], threads: int = 2,
                cfg: ReplayConfig | None = None) -> list[ReplayResult]:
    """Replay several clips in parallel threads (one ``MjData`` per clip); order of the results = input order."""
    cfg = cfg or ReplayConfig()
    inner = ReplayConfig(**{**cfg.__dict__, "threads": 1})
    if threads <= 1 or len(motions) <= 1:
        return [replay(robot, m, inner) for m in motions]
    with ThreadPoolExecutor(max_workers=int(threads)) as pool:
        return list(pool.map(lambda m: replay(robot, m, inner), motions))
