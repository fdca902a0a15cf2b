"""Kinematic replay of a robot motion in MuJoCo: contacts and foot geometry come from the simulator itself.

Per frame the loop only writes ``qpos``, runs ``mj_kinematics`` + ``mj_collision`` and copies body poses, joint
anchors/axes and the raw contact list into preallocated arrays; all geometry (foot-floor distances, CoM, contact
classification) is evaluated afterwards in bulk (:mod:`gbc_mj.sim.contacts`). MuJoCo releases the GIL inside its
calls, so frame chunks and clips run in parallel threads, one ``MjData`` each.

Simulator grounding: a first kinematics-only pass gives each foot's sole distance to the floor; stance frames
(slow feet) go into :func:`gbc_mj.post.ground.robust_ground_offset`; the root is shifted by minus that offset and
the final pass (kinematics + collision) runs on the shifted states.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from gbc_mj import rowops
from gbc_mj.derivatives import finite_difference
from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.post.ground import robust_ground_offset
from gbc_mj.robot.kinematics import buffer_address, raw_bytes, scratch_data
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.sim import contacts as _c
from gbc_mj.sim.dynamics import qacc_from_qvel, qvel_from_qpos, remember_derivatives, rne_to_inverse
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


def replay_model(robot: CompiledRobot, margin_m: float) -> mujoco.MjModel:
    """A private copy of the robot's model with the floor's collision margin set (the shared model stays
    untouched), made once per robot and margin (``robot.derived``)."""
    return robot.derived.get(_margin_model, float(margin_m))


def _margin_model(robot: CompiledRobot, margin_m: float) -> mujoco.MjModel:
    m = copy.copy(robot.model)
    m.geom_margin[robot.floor_geom_id] = margin_m
    return m


def motion_joint_order(robot: CompiledRobot, motion: RobotMotion) -> np.ndarray:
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


def motion_qpos(robot: CompiledRobot, motion: RobotMotion) -> np.ndarray:
    """(T, Q) qpos of a motion: root from ``root_pos_w``/``root_quat_w``, joints mapped by dof name.

    Raises:
        InvalidMotion: the motion lacks a joint of the robot.
    """
    joints = motion.joint_pos[:, motion_joint_order(robot, motion)]
    return np.asarray(robot.qpos_from(motion.root_pos_w, motion.root_quat_w, joints), dtype=np.float64)


def _chunks(t: int, n: int) -> list[tuple[int, int]]:
    edges = np.linspace(0, t, max(1, min(n, t)) + 1).astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]





@dataclass(frozen=True)
class _Layout:
    """Byte offsets (from ``qpos``) of the MjData fields the loop reads and writes; identical for every MjData
    of one model, so inputs are prepared once and each frame is one byte copy in and one out.

    Attributes:
        in_lo, in_hi: the input span: qpos .. qvel end (dynamics; qacc is copied on its own, the fields
            between qvel and qacc are large) or qpos end; padding in between keeps its reset value.
        out_lo, out_hi: the output span xpos .. xaxis end (xpos, xquat, xmat, xipos, ximat, xanchor, xaxis are
            consecutive).
        fields: (name, offset) of the input and output fields in the data buffer [bytes].
    """

    in_lo: int
    in_hi: int
    out_lo: int
    out_hi: int
    fields: tuple[tuple[str, int], ...]

    def off(self, name: str) -> int:
        return dict(self.fields)[name]


_OUT_FIELDS = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis")
_IN_FIELDS = ("qpos", "qvel", "qacc")


def _layout(model: mujoco.MjModel, data: mujoco.MjData, dyn: bool) -> _Layout:
    base = buffer_address(data.qpos)
    offs = {n: buffer_address(getattr(data, n)) - base for n in _OUT_FIELDS + _IN_FIELDS}
    ends = {n: offs[n] + getattr(data, n).nbytes for n in offs}
    order = [offs[n] for n in _OUT_FIELDS]
    if order != sorted(order) or min(order) < max(ends[n] for n in _IN_FIELDS):
        raise RuntimeError(f"unexpected MjData layout {offs}: replay needs MuJoCo's field order")  # pragma: no cover
    in_hi = ends["qvel"] if dyn else ends["qpos"]
    return _Layout(0, in_hi, offs["xpos"], ends["xaxis"], tuple(sorted(offs.items())))


def _plan(robot: CompiledRobot, margin_m: float, dyn: bool) -> tuple[mujoco.MjModel, _Layout, np.ndarray]:
    """(replay model, its layout, input-span bytes of a reset MjData), made once per robot, margin and mode."""
    return robot.derived.get(_build_plan, float(margin_m), dyn)


def _build_plan(robot: CompiledRobot, margin_m: float, dyn: bool) -> tuple[mujoco.MjModel, _Layout, np.ndarray]:
    model = replay_model(robot, margin_m)
    data = mujoco.MjData(model)
    lay = _layout(model, data, dyn)
    return model, lay, raw_bytes(buffer_address(data.qpos), lay.in_hi).copy()


def _input_rows(model: mujoco.MjModel, lay: _Layout, template: np.ndarray, qpos: np.ndarray, *,
                qvel: np.ndarray | None, qacc: np.ndarray | None) -> np.ndarray:
    """(T, in_hi) bytes: per frame the input span of a reset MjData with qpos (and qvel, qacc) filled in."""
    rows = np.repeat(template[None], qpos.shape[0], axis=0)
    for name, arr in (("qpos", qpos), ("qvel", qvel)):
        if arr is None or lay.off(name) >= lay.in_hi:
            continue
        o = lay.off(name)
        rows[:, o:o + arr.shape[1] * 8].view(np.float64)[:] = arr
    return rows


_SLOT = 32  # bytes copied per contact record and field group: dist + pos (32 bytes), geom + the next 24 bytes
_CONTACT_SLOTS = 16  # contacts per frame copied in the loop's fixed slots; more (rare) take a slower path
_CONTACT_DTYPE_NAMES = ("dist", "pos", "geom")


def _contact_dtype() -> np.dtype:
    """Structured dtype of one packed contact: the two 32-byte groups of an ``mjContact`` record."""
    return np.dtype({"names": list(_CONTACT_DTYPE_NAMES), "formats": ["<f8", ("<f8", (3,)), ("<i4", (2,))],
                     "offsets": [0, 8, _SLOT], "itemsize": 2 * _SLOT})


def _contact_source(data: mujoco.MjData, slots: int) -> np.ndarray:
    """A persistent (slots, 2, 32) byte view of the first contact records in MjData's arena: per record the
    bytes [dist, pos] and [geom, ...].

    MuJoCo writes contacts at the start of the (fixed) arena on every ``mj_collision``, so one view made here
    reads each frame's contacts with a single strided byte copy; records past ``ncon`` are stale and ignored.
    """
    data.ncon = slots
    con = data.contact
    addr = buffer_address(con.dist)
    item = int(con.dist.strides[0])
    offs = {f: buffer_address(getattr(con, f)) - addr for f in _CONTACT_DTYPE_NAMES}
    data.ncon = 0
    if offs["pos"] != 8 or offs["geom"] + _SLOT > item or item * slots > int(data.narena):  # pragma: no cover
        raise RuntimeError(f"unexpected mjContact layout {offs} (record {item} bytes)")
    raw = raw_bytes(addr, slots * item)
    return np.lib.stride_tricks.as_strided(raw, shape=(slots, 2, _SLOT), strides=(item, offs["geom"], 1))


def _packed_contacts(data: mujoco.MjData, lo: int) -> np.ndarray:
    """Contacts ``lo`` .. ncon of the current frame, packed (n, 2, 32) like the loop's slots (slow path)."""
    con = data.contact
    n = int(data.ncon) - lo
    out = np.zeros(n, dtype=_contact_dtype())
    out["dist"], out["pos"], out["geom"] = con.dist[lo:], con.pos[lo:], con.geom[lo:]
    return out.view(np.uint8).reshape(n, 2, _SLOT)


@dataclass
class _Pass:
    """Per-frame outputs of the replay loop, preallocated for the whole clip.

    ``block`` (T, out_hi - out_lo) holds the raw bytes of xpos .. xaxis per frame; the body and joint arrays
    are views into it. ``slots`` (T, S, 2, 32) holds the first S contact records of each frame.
    """

    block: np.ndarray
    slots: np.ndarray
    ncon: np.ndarray
    rne: np.ndarray | None
    body_pos: np.ndarray
    body_quat: np.ndarray
    body_mat: np.ndarray
    body_ipos: np.ndarray
    joint_anchor: np.ndarray
    joint_axis: np.ndarray


def _new_pass(model: mujoco.MjModel, lay: _Layout, t: int, dyn: bool) -> _Pass:
    block = np.empty((t, lay.out_hi - lay.out_lo), dtype=np.uint8)
    nb = model.nbody

    def field(name: str, width: int, count: int = nb) -> np.ndarray:
        o = lay.off(name) - lay.out_lo
        return block[:, o:o + count * width * 8].view(np.float64).reshape(t, count, width)

    return _Pass(block, np.empty((t, _CONTACT_SLOTS, 2, _SLOT), dtype=np.uint8), np.zeros(t, dtype=np.int64),
                 np.empty((t, model.nv)) if dyn else None,
                 field("xpos", 3), field("xquat", 4), field("xmat", 9).reshape(t, nb, 3, 3), field("xipos", 3),
                 field("xanchor", 3, model.njnt), field("xaxis", 3, model.njnt))


def _collision_pass(model: mujoco.MjModel, lay: _Layout, rows: np.ndarray, qacc: np.ndarray | None, out: _Pass, *,
                    lo: int, hi: int) -> list[tuple[int, np.ndarray]]:
    """Frames [lo, hi): kinematics + collision (+ RNE when ``out.rne`` is set).

    Per frame: one byte copy of the inputs into MjData, the MuJoCo calls, one byte copy of the body poses and
    one of the first contact records out. Returns the contacts beyond the slots as (frame, packed records).
    """
    data = scratch_data(model)
    if _layout(model, data, out.rne is not None) != lay:  # pragma: no cover - one layout per model
        raise RuntimeError("MjData layout differs between instances of one model")
    slots = out.slots.shape[1]
    src = _contact_source(data, slots)
    base = buffer_address(data.qpos)
    inp = raw_bytes(base + lay.in_lo, lay.in_hi - lay.in_lo)
    outv = raw_bytes(base + lay.out_lo, lay.out_hi - lay.out_lo)
    kin, col = mujoco.mj_kinematics, mujoco.mj_collision
    blk, cs, nco, frc = out.block, out.slots, out.ncon, out.rne
    extra: list[tuple[int, np.ndarray]] = []
    if frc is None:
        for t in range(lo, hi):
            inp[:] = rows[t]
            kin(model, data)
            col(model, data)
            blk[t] = outv
            nc = data.ncon
            if nc:
                nco[t] = nc
                cs[t] = src
                if nc > slots:
                    extra.append((t, _packed_contacts(data, slots)))
    else:
        compos, comvel, rne = mujoco.mj_comPos, mujoco.mj_comVel, mujoco.mj_rne
        acc = data.qacc
        for t in range(lo, hi):
            inp[:] = rows[t]
            acc[:] = qacc[t]
            kin(model, data)
            col(model, data)
            compos(model, data)
            comvel(model, data)
            rne(model, data, 1, frc[t])
            blk[t] = outv
            nc = data.ncon
            if nc:
                nco[t] = nc
                cs[t] = src
                if nc > slots:
                    extra.append((t, _packed_contacts(data, slots)))
    return extra


def _gather_contacts(out: _Pass, extra: list[tuple[int, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Flatten the per-frame contact slots (and overflow records) into (records (C,), frame (C,)), by frame."""
    slots = out.slots.shape[1]
    valid = np.arange(slots)[None, :] < np.minimum(out.ncon, slots)[:, None]
    frame = np.nonzero(valid)[0]
    recs = out.slots[valid]
    if extra:
        frame = np.concatenate([frame] + [np.full(r.shape[0], f) for f, r in extra])
        recs = np.concatenate([recs] + [r for _, r in extra])
        order = np.argsort(frame, kind="stable")
        frame, recs = frame[order], recs[order]
    recs = np.ascontiguousarray(recs).reshape(-1, 2 * _SLOT).view(_contact_dtype())[:, 0]
    return recs, frame


def _run_chunks(fn: Any, spans: list[tuple[int, int]], threads: int, *args: Any) -> list[Any]:
    if threads <= 1 or len(spans) <= 1:
        return [fn(*args, lo=lo, hi=hi) for lo, hi in spans]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(lambda s: fn(*args, lo=s[0], hi=s[1]), spans))


def _subtree_bodies(model: mujoco.MjModel, root_body_id: int) -> np.ndarray:
    """Bodies in the subtree of ``root_body_id`` (itself included)."""
    anc = np.arange(model.nbody)
    in_tree = anc == root_body_id
    for _ in range(model.nbody):  # walk each body up towards the world
        anc = model.body_parentid[anc]
        in_tree |= anc == root_body_id
    return np.flatnonzero(in_tree)


def _foot_floor_distance(robot: CompiledRobot, model: mujoco.MjModel, floor: _c.FloorFrame, out: _Pass) -> np.ndarray:
    """(T, F) lowest signed floor distance of each foot's geoms [m] (exact, from the body poses)."""
    geoms = [g for gs in robot.foot_geom_ids for g in gs]
    d = _c.geom_floor_distance(model, np.asarray(geoms, dtype=np.int64), out.body_pos, out.body_quat, floor,
                               body_mat_w=out.body_mat)
    cols, k = [], 0
    for gs in robot.foot_geom_ids:
        cols.append(rowops.amin(d[:, k:k + len(gs)]))
        k += len(gs)
    return np.stack(cols, axis=1)


def grounding_offset(foot_dist: np.ndarray, foot_pos_w: np.ndarray, dt: float, cfg: ReplayConfig) -> float:
    """Root height shift [m] (added to root z) so stance-phase soles rest on the floor.

    Stance = horizontal foot speed below ``cfg.stance_speed_mps`` and the sole within ``cfg.stance_band_m`` of
    the clip's low (5th percentile) sole height; the level is
    :func:`gbc_mj.post.ground.robust_ground_offset` of those samples.

    Args:
        foot_dist: (T, F) sole-floor distances [m] before grounding. foot_pos_w: (T, F, 3) foot sites [m].
    """
    speed = rowops.norm(finite_difference(foot_pos_w[..., :2], dt))
    stance = (speed < cfg.stance_speed_mps) & (foot_dist <= np.percentile(foot_dist, 5.0) + cfg.stance_band_m)
    return -float(robust_ground_offset(foot_dist, stance))


def replay(robot: CompiledRobot, motion: RobotMotion, cfg: ReplayConfig | None = None) -> ReplayResult:
    """Replay a motion kinematically in MuJoCo and measure contacts, foot distances, CoM and self-collision.

    Args:
        robot: a :class:`gbc_mj.robot.compile.CompiledRobot`.
        motion: the trajectory (joints mapped to the robot by dof name).
        cfg: replay settings (defaults: :class:`ReplayConfig`).

    Returns:
        A :class:`ReplayResult` on the grounded states (``root_z_offset_m`` = the shift applied).

    Raises:
        InvalidMotion: the motion lacks robot joints.
    """
    cfg = cfg or ReplayConfig()
    return replay_qpos(robot, motion_qpos(robot, motion), motion.dt, cfg)


def replay_qpos(robot: CompiledRobot, qpos: np.ndarray, dt: float, cfg: ReplayConfig | None = None) -> ReplayResult:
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
    model = robot.model
    floor = _c.floor_frame(model, robot.floor_geom_id)
    search = cfg.ground_search_m if cfg.grounding else 0.0
    if cfg.grounding and abs(float(floor.normal_w[2])) < 1.0 - 1e-9:
        raise ConfigError("replay: simulator grounding needs a horizontal floor (normal +z)")
    qvel = qacc = None
    if cfg.dynamics and _rne_is_inverse(model):
        qvel = qvel_from_qpos(model, qpos, dt)
        qacc = qacc_from_qvel(qvel, dt)
    out, (raw, frame) = _replay_pass(robot, qpos, qvel, qacc, margin_m=cfg.geom_margin_m + search, threads=cfg.threads)
    foot_dist = _foot_floor_distance(robot, model, floor, out)
    site_ids = np.asarray(robot.foot_site_ids, dtype=np.int64)
    foot_pos = _site_positions(model, site_ids, out)
    offset = 0.0
    if cfg.grounding:
        offset = grounding_offset(foot_dist, foot_pos, dt, cfg)
        qpos[:, 2] += offset
        if offset < -search:
            out, (raw, frame) = _replay_pass(robot, qpos, qvel, qacc, margin_m=cfg.geom_margin_m, threads=cfg.threads)
            foot_dist = _foot_floor_distance(robot, model, floor, out)
            foot_pos = _site_positions(model, site_ids, out)
        elif offset != 0.0:
            out.body_pos[:, 1:, 2] += offset
            out.body_ipos[:, 1:, 2] += offset
            out.joint_anchor[..., 2] += offset  # every joint sits on a robot body
            foot_pos[..., 2] += offset
            foot_dist = foot_dist + offset
            raw = _shift_contacts(raw, robot.floor_geom_id, offset)
    split = _split_within_margin(robot, raw, frame, t, cfg.geom_margin_m)
    geom_foot = np.full(model.ngeom, -1, dtype=np.int64)
    for f, geoms in enumerate(robot.foot_geom_ids):
        geom_foot[list(geoms)] = f
    min_floor = _min_floor_distance(robot, model, floor, out, foot_dist=foot_dist, split=split, cfg=cfg)
    sel = _subtree_bodies(model, robot.root_body_id)
    mass = model.body_mass[sel]
    com = np.tensordot(mass / mass.sum(), out.body_ipos[:, sel], axes=([0], [1]))
    qfrc = None
    if out.rne is not None and qvel is not None and qacc is not None:
        qfrc = rne_to_inverse(model, qpos, qvel, qacc, out.rne)
        remember_derivatives(qpos, dt, qvel, qacc)
    return ReplayResult(
        qpos=qpos, body_pos_w=out.body_pos, body_quat_w=out.body_quat, foot_pos_w=foot_pos,
        foot_floor_dist=foot_dist, foot_contact_sim=foot_dist <= cfg.contact_tol_m, min_floor_dist=min_floor,
        self_collision_depth=split.self_depth, com_pos_w=com,
        contact_frame=split.floor_frame, contact_pos_w=split.floor_pos_w, contact_dist=split.floor_dist,
        contact_foot=geom_foot[split.floor_geom], root_z_offset_m=offset, dt=dt,
        self_collision_pair=split.self_pair, qfrc_inverse=qfrc, joint_anchor_w=out.joint_anchor,
        joint_axis_w=out.joint_axis)


def _split_within_margin(robot: CompiledRobot, raw: np.ndarray, frame: np.ndarray, num_frames: int,
                         margin_m: float) -> _c.ContactSplit:
    """A pass's contacts (``raw``, at frames ``frame``) split into floor and self contacts, the floor contacts
    farther than ``margin_m`` dropped (the pass may have run with a wider margin, to search for the ground)."""
    geom = raw["geom"]
    is_floor = (geom[:, 0] == robot.floor_geom_id) | (geom[:, 1] == robot.floor_geom_id)
    dist = raw["dist"]
    keep = ~is_floor | (dist <= margin_m)
    if not keep.all():
        raw, frame, is_floor, dist, geom = raw[keep], frame[keep], is_floor[keep], dist[keep], geom[keep]
    return _c.split_contacts(robot.model, robot.floor_geom_id, num_frames, frame=frame, geom=geom.astype(np.int64),
                             dist=np.ascontiguousarray(dist), pos_w=np.ascontiguousarray(raw["pos"]),
                             is_floor=is_floor)


def _rne_is_inverse(model: mujoco.MjModel) -> bool:
    """True when RNE + armature/damping/stiffness terms reproduce ``mj_inverse`` without contacts (no tendons,
    gravity compensation, fluid forces or flex passive forces)."""
    return (model.ntendon == 0 and not np.any(model.body_gravcomp) and model.opt.density == 0
            and model.opt.viscosity == 0 and model.nflex == 0)


def _replay_pass(robot: CompiledRobot, qpos: np.ndarray, qvel: np.ndarray | None, qacc: np.ndarray | None, *,
                 margin_m: float, threads: int) -> tuple[_Pass, tuple[np.ndarray, np.ndarray]]:
    dyn = qvel is not None and qacc is not None
    model, lay, template = _plan(robot, margin_m, dyn)
    t = qpos.shape[0]
    rows = _input_rows(model, lay, template, qpos, qvel=qvel, qacc=qacc)
    out = _new_pass(model, lay, t, dyn)
    spans = _chunks(t, int(threads) if t >= 64 * int(threads) else 1)
    parts = _run_chunks(_collision_pass, spans, threads, model, lay, rows, qacc, out)
    return out, _gather_contacts(out, [e for p in parts for e in p])


def _shift_contacts(raw: np.ndarray, floor_geom_id: int, dz: float) -> np.ndarray:
    """Contacts after a rigid vertical robot shift by dz: floor gaps grow by dz, floor contact points (midpoints
    between the surfaces) move dz/2, robot-robot contact points move dz."""
    raw = raw.copy()
    is_floor = (raw["geom"] == floor_geom_id).any(axis=1)
    raw["dist"][is_floor] += dz
    raw["pos"][:, 2] += np.where(is_floor, 0.5 * dz, dz)
    return raw


def _site_positions(model: mujoco.MjModel, site_ids: np.ndarray, out: _Pass) -> np.ndarray:
    """(T, S, 3) world positions of sites from the body poses of a pass."""
    bid = model.site_bodyid[site_ids]
    return out.body_pos[:, bid] + np.einsum("tsij,sj->tsi", out.body_mat[:, bid], model.site_pos[site_ids])


def _min_floor_distance(robot: CompiledRobot, model: mujoco.MjModel, floor: _c.FloorFrame, out: _Pass, *,
                        foot_dist: np.ndarray, split: _c.ContactSplit, cfg: ReplayConfig) -> np.ndarray:
    """(T,) lowest robot geom vs floor: exact from the contacts within the margin, else bounded.

    When a frame has no floor contact within the margin, every geom is farther than the margin; the value is
    then the lowest foot distance or, for the other geoms, their box lower bound clipped at the margin.
    """
    t = out.body_pos.shape[0]
    from_contacts = _c.per_frame_min(t, split.floor_frame, split.floor_dist)
    res = np.minimum(from_contacts, rowops.amin(foot_dist))
    missing = np.flatnonzero(~np.isfinite(from_contacts))
    if missing.size:
        feet = {g for gs in robot.foot_geom_ids for g in gs}
        others = np.array([g for g in _c.floor_colliding_geoms(model, robot.floor_geom_id) if g not in feet],
                          dtype=np.int64)
        if others.size:
            lb = _c.geom_floor_lower_bound(model, others, out.body_pos[missing], out.body_quat[missing], floor,
                                           body_mat_w=out.body_mat[missing])
            res[missing] = np.minimum(res[missing], np.maximum(rowops.amin(lb), cfg.geom_margin_m))
    return res


def replay_many(robot: CompiledRobot, motions: Sequence[RobotMotion], threads: int = 2,
                cfg: ReplayConfig | None = None) -> list[ReplayResult]:
    """Replay several clips in parallel threads (one ``MjData`` per clip); order of the results = input order."""
    cfg = cfg or ReplayConfig()
    inner = ReplayConfig(**{**cfg.__dict__, "threads": 1})
    if threads <= 1 or len(motions) <= 1:
        return [replay(robot, m, inner) for m in motions]
    with ThreadPoolExecutor(max_workers=int(threads)) as pool:
        return list(pool.map(lambda m: replay(robot, m, inner), motions))
