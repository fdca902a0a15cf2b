"""Rerun recordings for review: one ``.rrd`` per clip, and a dataset summary. The only module importing rerun.

Entity layout of a clip recording (world is right-handed Z-up, metres; quaternions become xyzw only here):

- ``world`` view coordinates, ``world/floor``, ``world/robot/<body>/<geom>``: static geometry from the
  compiled MjModel, each geom with its local pose under its body; ``world/robot/<body>``: animated
  ``Transform3D``.
- ``world/human/joints`` / ``world/human/bones``: the scaled, aligned human skeleton.
- ``world/contacts/sim`` (foot sites, green = simulator contact), ``world/contacts/kinematic`` (floor markers,
  blue = kinematic-rule contact), ``world/contacts/floor_points``, ``world/penetration/floor`` and
  ``world/penetration/self`` (markers whose radius grows with the depth).
- ``plots/root/*``, ``plots/floor/*``, ``plots/joint_pos/<chain>`` (q per joint; ``.../limits``: lo, hi),
  ``plots/joint_vel/qd``, ``plots/limit_ratios/{max,limit}``, ``plots/torque_ratio/joints``,
  ``plots/contacts/<foot>``, ``plots/keypoint_error_cm``.
- ``report/summary`` (static markdown) and ``report/events`` (verdict and each check at its worst frame).

Every per-frame series is one columnar chunk (what ``send_columns`` sends), on the :data:`TIMELINE_FRAME`
sequence and the :data:`TIMELINE_TIME` duration [s] timelines. A clip's chunks are collected by
:class:`ChunkSink` and go to the stream in one ``send_chunks`` call; the static robot geometry and the series
styles are built once per model and reused, and the bulk columns (transforms, bones, scalars) are converted to
arrow once and sliced, because rerun's per-call archetype overhead (~0.2-0.3 ms) dominated a clip's cost.
Recordings are written with ``RecordingStream.save`` (never a viewer) into a temporary file that is renamed
into place when complete.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun import ComponentColumn

from gbc_mj.errors import ConfigError
from gbc_mj.human.joints import BODY_JOINT_NAMES, BODY_PARENTS
from gbc_mj.io.atomic import atomic_path
from gbc_mj.post.derivatives import finite_difference
from gbc_mj.types import ClipReport, ReplayResult, RobotMotion
from gbc_mj.viz.overlay import align_human_to_robot as align_human_to_robot
from gbc_mj.viz.overlay import heading_offset as heading_offset

if TYPE_CHECKING:
    from gbc_mj.sim.compile import CompiledRobot

_LOG = logging.getLogger(__name__)

TIMELINE_FRAME = "frame"  # sequence timeline: frame index k
TIMELINE_TIME = "time"  # duration timeline: k * dt [s]
TIMELINE_CLIP = "clip"  # sequence timeline of the dataset summary: rank by severity (0 = worst)

WORLD = "world"
ROBOT = "world/robot"
HUMAN = "world/human"
PLOTS = "plots"
REPORT = "report"

# Marker sizes [m] in the 3D view. A penetration marker's radius is base + gain * depth, capped, so a 1 cm
# penetration shows as a 3 cm ball: visible at full-body zoom, still ordered by depth.
_PEN_RADIUS_BASE_M = 0.01
_PEN_RADIUS_GAIN = 2.0
_PEN_RADIUS_MAX_M = 0.08
_FOOT_RADIUS_M = 0.025
_FLOOR_POINT_RADIUS_M = 0.006
_HUMAN_JOINT_RADIUS_M = 0.02
_HUMAN_BONE_RADIUS_M = 0.008
_FLOOR_HALF_SIZE_M = 5.0  # MuJoCo plane size 0 means infinite; draw 10 m x 10 m

_GREEN = (40, 200, 80, 255)
_GREY = (150, 150, 150, 160)
_BLUE = (50, 120, 255, 255)
_BLUE_FAINT = (50, 120, 255, 50)
_RED = (230, 40, 40, 255)
_ORANGE = (255, 150, 0, 255)
_YELLOW = (240, 220, 40, 255)
_LIMIT_COLOR = (255, 80, 80, 160)
_PALETTE = ((31, 119, 180, 255), (255, 127, 14, 255), (44, 160, 44, 255), (214, 39, 40, 255),
            (148, 103, 189, 255), (140, 86, 75, 255), (227, 119, 194, 255), (127, 127, 127, 255),
            (188, 189, 34, 255), (23, 190, 207, 255))  # matplotlib tab10
_HUMAN_COLOR = (255, 120, 200, 200)

_VERDICT_LEVEL = {"accepted": "INFO", "rejected": "WARN", "failed": "ERROR"}
_VERDICT_RANK = {"failed": 2, "rejected": 1, "accepted": 0}
_ENTITY_BAD = re.compile(r"[^A-Za-z0-9_\-.]")


def entity_name(name: str) -> str:
    """A model name made safe as one entity-path part (anything outside ``[A-Za-z0-9_-.]`` becomes ``_``)."""
    return _ENTITY_BAD.sub("_", name) or "_"


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> (..., 4) xyzw (Rerun's order)."""
    q = np.asarray(q)
    return q[..., [1, 2, 3, 0]]


def _time_index(frames: np.ndarray, dt: float) -> list[rr.TimeColumn]:
    frames = np.asarray(frames, dtype=np.int64)
    return [rr.TimeColumn(TIMELINE_FRAME, sequence=frames),
            rr.TimeColumn(TIMELINE_TIME, duration=frames * dt)]


def _f32(x: Any) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float32)


def _colors(mask: np.ndarray, on: tuple[int, ...], off: tuple[int, ...]) -> np.ndarray:
    return np.where(np.asarray(mask, bool).reshape(-1, 1), np.array(on, np.uint8), np.array(off, np.uint8))


# -- human skeleton ------------------------------------------------------------------------------------------

def skeleton_chains(parents: Sequence[int] = BODY_PARENTS) -> list[list[int]]:
    """Split a kinematic tree into chains (each a joint path; a branch starts again at its parent joint).

    For SMPL this gives 5 chains (two legs, spine to head, two arms) covering every bone exactly once.
    """
    children: dict[int, list[int]] = {}
    for j, par in enumerate(parents):
        children.setdefault(par, []).append(j)
    chains: list[list[int]] = []
    starts = [(children[-1][0], None)]
    while starts:
        j, par = starts.pop(0)
        chain = [] if par is None else [par]
        while True:
            chain.append(j)
            kids = children.get(j, [])
            if not kids:
                break
            starts.extend((k, j) for k in kids[1:])
            j = kids[0]
        if len(chain) > 1:
            chains.append(chain)
    return chains


def _chain_strips(pos: np.ndarray, chains: list[list[int]]) -> np.ndarray:
    """(T, J, 3) joints -> (T * len(chains), L, 3) strips, frame-major; shorter chains repeat their last joint
    (a zero-length segment draws nothing) so the whole column is one dense array."""
    width = max(len(c) for c in chains)
    table = np.array([c + [c[-1]] * (width - len(c)) for c in chains])
    return pos[:, table].reshape(-1, width, 3)


def joint_groups(model: mujoco.MjModel, dof_names: Sequence[str]) -> dict[str, list[int]]:
    """Joints grouped by kinematic chain: entity-safe chain name -> DOF indices (in ``dof_names`` order).

    A chain starts below the nearest branching body (or the world), so a humanoid gives its legs, waist and
    arms; the chain is named after its first body (``_link`` dropped). Names not in the model go to ``other``.
    """
    parent = model.body_parentid
    nchild = np.bincount(parent[1:], minlength=model.nbody)
    groups: dict[str, list[int]] = {}
    for j, dof in enumerate(dof_names):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, dof)
        if jid < 0:
            groups.setdefault("other", []).append(j)
            continue
        head = int(model.jnt_bodyid[jid])
        while parent[head] != 0 and nchild[parent[head]] < 2:
            head = int(parent[head])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, head) or f"body_{head}"
        groups.setdefault(entity_name(name.removesuffix("_link")), []).append(j)
    return groups


# -- static robot geometry -----------------------------------------------------------------------------------

def _geom_archetype(model: mujoco.MjModel, g: int, rgba: np.ndarray) -> Any | None:
    """The Rerun archetype drawing geom ``g`` at its entity's origin (its local pose is logged apart)."""
    gtype = int(model.geom_type[g])
    size = model.geom_size[g]
    color = [rgba]
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if gtype == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:  # Rerun capsules run from (0,0,0) to (0,0,length)
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]],
                             colors=color, fill_mode="solid")
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[[0, 0, 0]], colors=color,
                              fill_mode="solid")
    if gtype == mujoco.mjtGeom.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        fa, fn = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        verts = _f32(model.mesh_vert[va:va + vn])
        faces = np.ascontiguousarray(model.mesh_face[fa:fa + fn], dtype=np.uint32)
        return rr.Mesh3D(vertex_positions=verts, triangle_indices=faces,
                         vertex_normals=_vertex_normals(verts, faces), albedo_factor=rgba)
    return None  # hfield / sdf / plane on a robot body: not drawn


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (V, 3) float32, so meshes are shaded."""
    tri = verts[faces]
    fnorm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(verts)
    for k in range(3):
        np.add.at(vn, faces[:, k], fnorm)
    n = np.linalg.norm(vn, axis=1, keepdims=True)
    return _f32(vn / np.where(n > 0, n, 1.0))


def body_entity_paths(model: mujoco.MjModel) -> list[str]:
    """Entity path of every body (index = body id; body 0, the world, is ``world``). Names are made unique."""
    paths = [WORLD]
    seen: set[str] = set()
    for b in range(1, model.nbody):
        name = entity_name(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}")
        if name in seen:
            name = f"{name}_{b}"
        seen.add(name)
        paths.append(f"{ROBOT}/{name}")
    return paths


class ChunkSink:
    """Collects what would be ``rec.log(..., static=True)`` / ``rec.send_columns(...)`` calls as Rerun chunks,
    so a whole recording goes to the stream in ONE ``send_chunks`` call (each ``log``/``send_columns`` call
    costs ~0.3 ms of fixed overhead; building a chunk costs a fraction of that)."""

    def __init__(self) -> None:
        self.chunks: list[rr.chunk.Chunk] = []

    def log(self, path: str, *archetypes: Any, static: bool = True) -> None:
        """One static row of ``archetypes`` at ``path`` (only static data goes in this way)."""
        if not static:
            raise ValueError("ChunkSink.log: only static data (temporal data goes in through send_columns)")
        cols = []
        for arch in archetypes:
            for batch in arch.as_component_batches():
                n = len(batch.as_arrow_array())
                cols.append(ComponentColumn(batch.component_descriptor(), batch, lengths=[n]))
        self.chunks.append(rr.chunk.Chunk.from_columns(path, [], cols))

    def send_columns(self, path: str, indexes: Sequence[Any], columns: Any) -> None:
        """Columnar data at ``path`` (as ``RecordingStream.send_columns``)."""
        self.chunks.append(rr.chunk.Chunk.from_columns(path, indexes, columns))

    def flush_to(self, rec: rr.RecordingStream) -> None:
        """Send every collected chunk in one call."""
        if self.chunks:
            rec.send_chunks(self.chunks)
        self.chunks = []


_Sink = rr.RecordingStream | ChunkSink  # where the _log_* helpers write (both have log / send_columns)

_GEOMETRY_CACHE: dict[int, tuple[mujoco.MjModel, list[Any], list[str], list[int]]] = {}
_GEOMETRY_CACHE_SIZE = 8  # models whose static geometry chunks are kept (one per robot in a batch run)


def robot_geometry_chunks(model: mujoco.MjModel) -> tuple[list[Any], list[str], list[int]]:
    """The static floor + robot geometry as Rerun chunks, built once per model and reused by every clip.

    Returns:
        (chunks, body entity paths (index = body id), ids of the bodies that got geometry).
    """
    hit = _GEOMETRY_CACHE.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1], hit[2], hit[3]
    sink = ChunkSink()
    paths, drawn = _build_robot_geometry(sink, model)
    _GEOMETRY_CACHE[id(model)] = (model, sink.chunks, paths, drawn)  # holds the model: its id stays unique
    while len(_GEOMETRY_CACHE) > _GEOMETRY_CACHE_SIZE:
        del _GEOMETRY_CACHE[next(iter(_GEOMETRY_CACHE))]
    return sink.chunks, paths, drawn


def log_robot_geometry(rec: rr.RecordingStream, model: mujoco.MjModel) -> tuple[list[str], list[int]]:
    """Log the floor and every visible robot geom as static data (one ``send_chunks`` call, cached per model).

    Returns:
        The body entity paths (index = body id) and the ids of the bodies that got geometry (only those need
        an animated transform).
    """
    chunks, paths, drawn = robot_geometry_chunks(model)
    rec.send_chunks(chunks)
    return list(paths), list(drawn)


def _build_robot_geometry(rec: Any, model: mujoco.MjModel) -> tuple[list[str], list[int]]:
    paths = body_entity_paths(model)
    seen: set[str] = set()
    drawn: set[int] = set()
    for g in range(model.ngeom):
        rgba = (np.clip(model.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
        if rgba[3] == 0:
            continue
        body = int(model.geom_bodyid[g])
        if body == 0:
            if int(model.geom_type[g]) == mujoco.mjtGeom.mjGEOM_PLANE:
                sx, sy = (float(s) if s > 0 else _FLOOR_HALF_SIZE_M for s in model.geom_size[g][:2])
                rec.log(f"{WORLD}/floor", rr.Boxes3D(half_sizes=[[sx, sy, 0.0005]],
                                                     centers=[model.geom_pos[g] - [0, 0, 0.0005]],
                                                     colors=[[200, 200, 200, 90]], fill_mode="solid"),
                        static=True)
            continue
        arch = _geom_archetype(model, g, rgba)
        if arch is None:
            continue
        name = entity_name(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}")
        path = f"{paths[body]}/{name}"
        if path in seen:
            path = f"{path}_{g}"
        seen.add(path)
        drawn.add(body)
        local = rr.Transform3D(translation=model.geom_pos[g], quaternion=wxyz_to_xyzw(model.geom_quat[g]))
        rec.log(path, local, arch, static=True)
    return paths, sorted(drawn)


# -- per-clip recording --------------------------------------------------------------------------------------

def record_clip(path_rrd: str | os.PathLike[str], robot: CompiledRobot, motion: RobotMotion,
                replay: ReplayResult, report: ClipReport | None = None,
                human_pos_w: np.ndarray | None = None, *,
                torques: np.ndarray | None = None, app_id: str = "gbc_mj") -> Path:
    """Write one clip's review recording (no viewer).

    Args:
        path_rrd: output ``.rrd`` file (parents created; written atomically).
        robot: the compiled robot the motion was replayed on.
        motion: the final trajectory (joint angles, contacts, keypoint errors).
        replay: the replay of ``motion`` (body poses, foot sites, floor contacts, self-collision depth).
        report: the clip's check report (summary document and timeline events), or None.
        human_pos_w: (T, 22, 3) human joints, world [m], already scaled and aligned (see
            :func:`align_human_to_robot`), or None.
        torques: (T, N) joint torques [N·m] (inverse dynamics) for the torque-ratio plots, or None.
        app_id: Rerun application id.

    Returns:
        The written path.

    Raises:
        ConfigError: when the arrays do not belong together (frame counts, joint counts, body counts).
    """
    path = Path(path_rrd)
    _check_inputs(robot, motion, replay, human_pos_w, torques)
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(app_id, recording_id=motion.title or None, send_properties=False)
        rec.save(tmp, default_blueprint=clip_blueprint(list(joint_groups(robot.model, robot.dof_names)),
                                                        with_torques=torques is not None))
        try:
            geometry, body_paths, drawn = robot_geometry_chunks(robot.model)
            sink = ChunkSink()  # everything per clip goes out in one send_chunks call
            sink.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            sink.chunks.extend(geometry)
            _log_body_transforms(sink, body_paths, drawn, replay)
            if human_pos_w is not None:
                _log_human(sink, np.asarray(human_pos_w), replay.dt)
            _log_contacts(sink, robot, motion, replay, body_paths)
            _log_series(sink, robot, motion, replay, torques)
            if report is not None:
                _log_report(sink, report, replay.dt)
            sink.flush_to(rec)
        finally:
            rec.flush()
            rec.disconnect()
    return path


def _check_inputs(robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
                  human_pos_w: np.ndarray | None, torques: np.ndarray | None) -> None:
    t = replay.num_frames
    n = len(robot.dof_names)
    own = f"record_clip({motion.title or '<untitled>'})"
    if motion.num_frames != t:
        raise ConfigError(f"{own}: motion has {motion.num_frames} frames but the replay has {t}")
    if replay.body_pos_w.shape[1] != robot.model.nbody:
        raise ConfigError(f"{own}: replay has {replay.body_pos_w.shape[1]} bodies, model {robot.name!r} has "
                          f"{robot.model.nbody}")
    if tuple(motion.dof_names) != tuple(robot.dof_names):
        raise ConfigError(f"{own}: motion dof_names do not match robot {robot.name!r} "
                          "(map joints by name first)")
    if human_pos_w is not None and np.shape(human_pos_w) != (t, 22, 3):
        raise ConfigError(f"{own}: human_pos_w has shape {np.shape(human_pos_w)}, expected ({t}, 22, 3)")
    if torques is not None and np.shape(torques) != (t, n):
        raise ConfigError(f"{own}: torques has shape {np.shape(torques)}, expected ({t}, {n})")


class _ArrowBatch:
    """A ready arrow array posing as a component batch (``ComponentBatchLike``): lets one archetype conversion
    be sliced into many columns without converting again."""

    def __init__(self, descriptor: Any, array: Any) -> None:
        self._descriptor, self._array = descriptor, array

    def component_descriptor(self) -> Any:
        return self._descriptor

    def as_arrow_array(self) -> Any:
        return self._array


def _log_body_transforms(rec: _Sink, body_paths: list[str], bodies: Sequence[int],
                         replay: ReplayResult) -> None:
    """One ``Transform3D`` column per drawn body; the (B * T) rows are converted to arrow once, then sliced."""
    t = replay.num_frames
    idx = _time_index(np.arange(t), replay.dt)
    bodies = list(bodies)
    if not bodies or t == 0:
        return
    pos = _f32(replay.body_pos_w[:, bodies].transpose(1, 0, 2).reshape(-1, 3))  # body-major
    quat = _f32(wxyz_to_xyzw(replay.body_quat_w[:, bodies]).transpose(1, 0, 2).reshape(-1, 4))
    full = [(c.descriptor, c.component_batch.as_arrow_array())
            for c in rr.Transform3D.columns(translation=pos, quaternion=quat)]
    for k, b in enumerate(bodies):
        rec.send_columns(body_paths[b], indexes=idx,
                         columns=[ComponentColumn(d, _ArrowBatch(d, a.slice(k * t, t))) for d, a in full])


def _log_human(rec: _Sink, human_pos_w: np.ndarray, dt: float) -> None:
    t = human_pos_w.shape[0]
    idx = _time_index(np.arange(t), dt)
    rec.log(f"{HUMAN}/joints", rr.Points3D.from_fields(radii=_HUMAN_JOINT_RADIUS_M, colors=_HUMAN_COLOR,
                                                       labels=list(BODY_JOINT_NAMES), show_labels=False),
            static=True)
    rec.log(f"{HUMAN}/bones", rr.LineStrips3D.from_fields(radii=_HUMAN_BONE_RADIUS_M, colors=_HUMAN_COLOR),
            static=True)
    rec.send_columns(f"{HUMAN}/joints", indexes=idx,
                     columns=rr.Points3D.columns(positions=_f32(human_pos_w.reshape(-1, 3))).partition(
                         np.full(t, 22)))
    chains = skeleton_chains()
    rec.send_columns(f"{HUMAN}/bones", indexes=idx,
                     columns=[strips_column(_chain_strips(human_pos_w, chains)).partition(np.full(t, len(chains)))])


def strips_column(strips: np.ndarray) -> ComponentColumn:
    """``LineStrips3D`` strips column of (S, L, 3) equal-length strips, built straight from the dense array.

    Same arrow data as ``rr.LineStrips3D.columns(strips=...)`` (whose conversion loops over strips in Python,
    ~1 us a strip: 15 000 strips for a minute of skeleton), unit-partitioned (one strip a row) like it.
    """
    strips = _f32(strips)
    n, length = strips.shape[:2]
    template = next(iter(rr.LineStrips3D.columns(strips=np.zeros((1, 2, 3), np.float32))))
    typ = template.component_batch.as_arrow_array().type
    points = pa.FixedSizeListArray.from_arrays(pa.array(strips.reshape(-1)), type=typ.value_type)
    offsets = pa.array(np.arange(0, (n + 1) * length, length, dtype=np.int32))
    arr = pa.ListArray.from_arrays(offsets, points, type=typ)
    return ComponentColumn(template.descriptor, _ArrowBatch(template.descriptor, arr))


def _log_contacts(rec: _Sink, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
                  body_paths: list[str]) -> None:
    t = replay.num_frames
    idx = _time_index(np.arange(t), replay.dt)
    f = replay.foot_pos_w.shape[1]
    if f:
        feet = _f32(replay.foot_pos_w.reshape(-1, 3))
        rec.log(f"{WORLD}/contacts/sim", rr.Points3D.from_fields(radii=_FOOT_RADIUS_M), static=True)
        rec.send_columns(f"{WORLD}/contacts/sim", indexes=idx, columns=rr.Points3D.columns(
            positions=feet, colors=_colors(replay.foot_contact_sim, _GREEN, _GREY)).partition(np.full(t, f)))
        if motion.foot_contact is not None and motion.foot_contact.shape[1] == f:
            on_floor = feet.copy()
            on_floor[:, 2] = 0.0
            rec.log(f"{WORLD}/contacts/kinematic", rr.Points3D.from_fields(radii=1.6 * _FOOT_RADIUS_M),
                    static=True)
            rec.send_columns(f"{WORLD}/contacts/kinematic", indexes=idx, columns=rr.Points3D.columns(
                positions=on_floor, colors=_colors(motion.foot_contact, _BLUE, _BLUE_FAINT)).partition(
                    np.full(t, f)))
    # Robot-floor contact points: all of them small, the penetrating ones as markers sized by depth.
    frame = replay.contact_frame
    order = np.flatnonzero((frame >= 0) & (frame < t))
    order = order[np.argsort(frame[order], kind="stable")]
    frame, pos, dist, foot = frame[order], replay.contact_pos_w[order], replay.contact_dist[order], \
        replay.contact_foot[order]
    counts = np.bincount(frame, minlength=t)[:t] if frame.size else np.zeros(t, np.int64)
    rec.log(f"{WORLD}/contacts/floor_points", rr.Points3D.from_fields(radii=_FLOOR_POINT_RADIUS_M),
            static=True)
    rec.send_columns(f"{WORLD}/contacts/floor_points", indexes=idx, columns=rr.Points3D.columns(
        positions=_f32(pos), colors=_colors(foot >= 0, _YELLOW, _ORANGE)).partition(counts))
    pen = dist < 0
    pen_counts = np.bincount(frame[pen], minlength=t)[:t] if pen.any() else np.zeros(t, np.int64)
    depth = -dist[pen]
    rec.send_columns(f"{WORLD}/penetration/floor", indexes=idx, columns=rr.Points3D.columns(
        positions=_f32(pos[pen]), colors=_colors(foot[pen] >= 0, _ORANGE, _RED),
        radii=_f32(np.minimum(_PEN_RADIUS_BASE_M + _PEN_RADIUS_GAIN * depth, _PEN_RADIUS_MAX_M))).partition(
            pen_counts))
    # Self-collision: a marker between the two deepest-penetrating bodies' origins.
    depth_self = replay.self_collision_depth
    hit = depth_self > 0
    if replay.self_collision_pair is not None:
        pair = replay.self_collision_pair
        hit &= (pair >= 0).all(axis=1)
        k = np.flatnonzero(hit)
        mid = 0.5 * (replay.body_pos_w[k, pair[k, 0]] + replay.body_pos_w[k, pair[k, 1]])
    else:
        k = np.flatnonzero(hit)
        mid = replay.com_pos_w[k]
    names = [f"{body_paths[a].rsplit('/', 1)[-1]} / {body_paths[b].rsplit('/', 1)[-1]}"
             for a, b in (replay.self_collision_pair[k] if replay.self_collision_pair is not None else [])]
    cols = rr.Points3D.columns(
        positions=_f32(mid), colors=np.tile(np.array(_RED, np.uint8), (k.size, 1)),
        radii=_f32(np.minimum(_PEN_RADIUS_BASE_M + _PEN_RADIUS_GAIN * depth_self[k], _PEN_RADIUS_MAX_M)),
        labels=names if names else None)
    rec.send_columns(f"{WORLD}/penetration/self", indexes=idx, columns=cols.partition(hit.astype(np.int64)))


_STYLE_CACHE: dict[tuple[Any, ...], Any] = {}
_STYLE_CACHE_SIZE = 512  # static series-style chunks kept (a few dozen per robot)


def _send_series(rec: _Sink, path: str, idx: list[rr.TimeColumn], values: np.ndarray,
                 names: Sequence[str], colors: Sequence[tuple[int, ...]] | None = None) -> None:
    """A (T,) or (T, K) series at ``path``: its static ``SeriesLines`` style, then one ``Scalars`` column.

    Into a :class:`ChunkSink`, the style chunk is cached by (path, names, colours) (the same for every clip of
    a robot) and the scalars go straight from the float64 array into arrow (the data ``Scalars.columns``
    would build, without its per-call archetype overhead).
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    colors_l = None if colors is None else [tuple(c) for c in colors]
    if not isinstance(rec, ChunkSink):
        rec.log(path, rr.SeriesLines(names=list(names), colors=colors_l), static=True)
        rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=values))
        return
    key = (path, tuple(names), None if colors_l is None else tuple(colors_l))
    style = _STYLE_CACHE.get(key)
    if style is None:
        tmp = ChunkSink()
        tmp.log(path, rr.SeriesLines(names=list(names), colors=colors_l), static=True)
        style = _STYLE_CACHE[key] = tmp.chunks[0]
        while len(_STYLE_CACHE) > _STYLE_CACHE_SIZE:
            del _STYLE_CACHE[next(iter(_STYLE_CACHE))]
    rec.chunks.append(style)
    desc = _scalars_descriptor()
    t = values.shape[0]
    width = 1 if values.ndim == 1 else values.shape[1]
    col = ComponentColumn(desc, _ArrowBatch(desc, pa.array(values.reshape(-1))), lengths=np.full(t, width))
    rec.send_columns(path, indexes=idx, columns=[col])


_SCALARS_DESCRIPTOR: list[Any] = []


def _scalars_descriptor() -> Any:
    """The ``Scalars:scalars`` component descriptor (taken from rerun itself, once)."""
    if not _SCALARS_DESCRIPTOR:
        _SCALARS_DESCRIPTOR.append(next(iter(rr.Scalars.columns(scalars=np.zeros(1)))).descriptor)
    return _SCALARS_DESCRIPTOR[0]


def _log_series(rec: _Sink, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
                torques: np.ndarray | None) -> None:
    t = replay.num_frames
    idx = _time_index(np.arange(t), replay.dt)
    root = replay.body_pos_w[:, robot.root_body_id]
    _send_series(rec, f"{PLOTS}/root/height", idx, root[:, 2], ["root z [m]"])
    _send_series(rec, f"{PLOTS}/root/com_height", idx, replay.com_pos_w[:, 2], ["CoM z [m]"])
    _send_series(rec, f"{PLOTS}/floor/min_floor_dist", idx, replay.min_floor_dist, ["min floor distance [m]"])
    _send_series(rec, f"{PLOTS}/floor/self_collision_depth", idx, replay.self_collision_depth,
                 ["self-collision depth [m]"], [_RED])
    q = motion.joint_pos
    qd = finite_difference(q, motion.dt)
    lim = np.asarray(robot.joint_limits, dtype=np.float64)
    vlim = np.asarray(robot.velocity_limits, dtype=np.float64)
    eff = np.asarray(robot.effort_limits, dtype=np.float64)
    # One entity per kinematic chain (legs, waist, arms), one series per joint, so a plot shows a limb. Limits
    # are constant: each chain's go in as a 2-row series (first and last frame) drawn as flat lines in the
    # joint's colour, so the per-frame payload is the joint values alone.
    ends = _time_index(np.array([0, t - 1]), replay.dt)
    for group, members in joint_groups(robot.model, robot.dof_names).items():
        colors = [_PALETTE[k % len(_PALETTE)] for k in range(len(members))]
        names = [robot.dof_names[j] for j in members]
        _send_series(rec, f"{PLOTS}/joint_pos/{group}", idx, q[:, members], [f"{n} [rad]" for n in names],
                     colors)
        lohi = lim[members].T.reshape(-1)  # lo of every member, then hi of every member
        _send_series(rec, f"{PLOTS}/joint_pos/{group}/limits", ends, np.stack((lohi, lohi)),
                     [f"{n} lo" for n in names] + [f"{n} hi" for n in names],
                     [(*c[:3], 110) for c in colors] * 2)
    # Velocities and torque ratios: one multi-series entity each (a row per frame costs ~36 bytes of index and
    # row id per entity, so 29 entities would be ~5x larger than one with 29 values per row).
    _send_series(rec, f"{PLOTS}/joint_vel/qd", idx, qd, [f"{d} [rad/s]" for d in robot.dof_names])
    ratio_names = ["1 = limit"]
    vknown = np.flatnonzero(np.isfinite(vlim) & (vlim > 0))
    ratio_cols: list[np.ndarray] = []
    if vknown.size:
        ratio_cols.append(np.max(np.abs(qd[:, vknown]) / vlim[vknown], axis=1))
        ratio_names.append("max |qd| / velocity limit")
    if torques is not None:
        known = np.flatnonzero(np.isfinite(eff) & (eff > 0))
        if known.size:
            ratio = np.abs(np.asarray(torques, np.float64)[:, known]) / eff[known]
            _send_series(rec, f"{PLOTS}/torque_ratio/joints", idx, ratio,
                         [f"{robot.dof_names[j]} |tau| / limit" for j in known])
            ratio_cols.append(ratio.max(axis=1))
            ratio_names.append("max |tau| / effort limit")
    if ratio_cols:
        _send_series(rec, f"{PLOTS}/limit_ratios/max", idx, np.column_stack(ratio_cols), ratio_names[1:],
                     [_ORANGE, _RED][:len(ratio_cols)])
        _send_series(rec, f"{PLOTS}/limit_ratios/limit", ends, np.ones(2), ratio_names[:1], [_LIMIT_COLOR])
    for fi in range(replay.foot_pos_w.shape[1]):
        fname = entity_name(robot.foot_names[fi] if fi < len(robot.foot_names) else f"foot_{fi}")
        cols = [replay.foot_contact_sim[:, fi].astype(np.float64)]
        names = ["sim"]
        if motion.foot_contact is not None and motion.foot_contact.shape[1] > fi:
            cols.append(motion.foot_contact[:, fi].astype(np.float64))
            names.append("kinematic")
        _send_series(rec, f"{PLOTS}/contacts/{fname}", idx, np.column_stack(cols), names,
                     [_GREEN, _BLUE][:len(cols)])
        _send_series(rec, f"{PLOTS}/contacts/{fname}_height", idx, replay.foot_floor_dist[:, fi],
                     ["foot floor distance [m]"])
    if motion.keypoint_error_m is not None:
        _send_series(rec, f"{PLOTS}/keypoint_error_cm", idx, 100.0 * motion.keypoint_error_m.mean(axis=1),
                     ["mean keypoint error [cm]"])


# -- reports -------------------------------------------------------------------------------------------------

def _fmt(v: float | None) -> str:
    if v is None or not math.isfinite(float(v)):
        return "–"
    v = float(v)
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"


def report_markdown(report: ClipReport) -> str:
    """The report as a markdown document: verdict, reasons, one table row per check (failed first)."""
    lines = [f"# {report.clip or '<clip>'}: **{report.verdict.upper()}**", "",
             f"robot `{report.robot}` · {report.frames} frames at {report.fps:g} fps", ""]
    if report.reasons:
        lines += ["## Reasons", *[f"- {r}" for r in report.reasons], ""]
    lines += ["## Checks", "", "| check | passed | value | threshold | unit | worst frame |",
              "|---|---|---|---|---|---|"]
    for name, c in sorted(report.checks.items(), key=lambda kv: (kv[1].passed, kv[0])):
        lines.append(f"| {name} | {'✅' if c.passed else '❌'} | {_fmt(c.value)} | {_fmt(c.threshold)} | "
                     f"{c.unit} | {'–' if c.worst_frame is None else c.worst_frame} |")
    if report.keypoint_error_cm:
        kp = report.keypoint_error_cm
        lines += ["", "## Retarget keypoint error [cm]", "",
                  " · ".join(f"{k} {_fmt(kp.get(k))}" for k in ("mean", "median", "p95", "max"))]
    if report.sim_vs_heuristic_agreement is not None:
        lines += ["", f"Sim vs kinematic contact agreement: {_fmt(report.sim_vs_heuristic_agreement)}"]
    if report.timings_s:
        lines += ["", "## Timings [s]", "", " · ".join(f"{k} {v:.3f}" for k, v in report.timings_s.items())]
    return "\n".join(lines) + "\n"


def _log_report(rec: _Sink, report: ClipReport, dt: float) -> None:
    rec.log(f"{REPORT}/summary", rr.TextDocument(report_markdown(report), media_type=rr.MediaType.MARKDOWN),
            static=True)
    last = max(report.frames - 1, 0)
    frames = [0]
    texts = [f"verdict: {report.verdict}" + (f" ({'; '.join(report.reasons)})" if report.reasons else "")]
    levels = [_VERDICT_LEVEL[report.verdict]]
    for name, c in report.checks.items():
        if c.worst_frame is None and c.passed:
            continue
        frames.append(min(max(int(c.worst_frame or 0), 0), last))
        texts.append(f"{name} {'passed' if c.passed else 'FAILED'}: {_fmt(c.value)} {c.unit} "
                     f"(threshold {_fmt(c.threshold)}){'' if c.worst_frame is not None else ' [clip-level]'}")
        levels.append("DEBUG" if c.passed else "ERROR")
    order = np.argsort(frames, kind="stable")
    rec.send_columns(f"{REPORT}/events", indexes=_time_index(np.asarray(frames)[order], dt),
                     columns=rr.TextLog.columns(text=[texts[i] for i in order],
                                                level=[levels[i] for i in order]))


def clip_blueprint(joint_group_names: Sequence[str] = (), with_torques: bool = True) -> rrb.Blueprint:
    """The default layout: 3D scene + events on the left, time series in the middle, the report on the right.

    Args:
        joint_group_names: the chains of :func:`joint_groups` (a joint-angle tab each; none = one for all).
        with_torques: add the per-joint torque-ratio tab.
    """
    if joint_group_names:
        plots = [rrb.TimeSeriesView(origin=f"/{PLOTS}/joint_pos/{g}", name=f"{g}: angles vs limits")
                 for g in joint_group_names]
    else:
        plots = [rrb.TimeSeriesView(origin=f"/{PLOTS}/joint_pos", name="Joint angles vs limits")]
    plots += [rrb.TimeSeriesView(origin=f"/{PLOTS}/joint_vel", name="Joint velocities"),
              rrb.TimeSeriesView(origin=f"/{PLOTS}/limit_ratios", name="Velocity / torque limit ratios")]
    if with_torques:
        plots.append(rrb.TimeSeriesView(origin=f"/{PLOTS}/torque_ratio", name="Torque ratio per joint"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin=f"/{WORLD}", name="Robot, human, contacts (Z up)"),
                rrb.TextLogView(origin=f"/{REPORT}/events", name="Verdict and checks"),
                row_shares=[3, 1]),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"/{PLOTS}/root", name="Root / CoM height"),
                rrb.Tabs(*plots),
                rrb.TimeSeriesView(origin=f"/{PLOTS}/contacts", name="Foot contacts"),
                rrb.TimeSeriesView(origin=f"/{PLOTS}/floor", name="Floor distance / self-collision"),
                row_shares=[1, 2, 1, 1]),
            rrb.TextDocumentView(origin=f"/{REPORT}/summary", name="Report"),
            column_shares=[3, 2, 1.3]),
        collapse_panels=False,
    )


# -- dataset summary -----------------------------------------------------------------------------------------

def _excess(report: ClipReport) -> float:
    """How far the worst failed check is beyond its threshold, as |value / threshold| (0 when none failed)."""
    worst = 0.0
    for c in report.checks.values():
        if not c.passed and math.isfinite(c.value) and math.isfinite(c.threshold) and c.threshold != 0:
            worst = max(worst, abs(c.value / c.threshold))
    return worst


def severity_order(reports: Sequence[ClipReport]) -> list[int]:
    """Indices of ``reports``, worst first: failed, rejected (more failed checks, larger excess), accepted."""
    def key(i: int) -> tuple[Any, ...]:
        r = reports[i]
        n_failed = sum(not c.passed for c in r.checks.values())
        return (-_VERDICT_RANK[r.verdict], -n_failed, -_excess(r), r.clip)
    return sorted(range(len(reports)), key=key)


def _metric_names(reports: Sequence[ClipReport]) -> list[str]:
    names: list[str] = []
    for r in reports:
        for n in r.checks:
            if n not in names:
                names.append(n)
    return names


def summary_markdown(reports: Sequence[ClipReport]) -> str:
    """A markdown table with one row per clip, worst first, and one column per check value (❌ = failed)."""
    order = severity_order(reports)
    metrics = _metric_names(reports)
    counts = {v: sum(r.verdict == v for r in reports) for v in ("accepted", "rejected", "failed")}
    lines = [f"# Dataset summary: {len(reports)} clips", "",
             " · ".join(f"{k} {v}" for k, v in counts.items()), "",
             "| rank | clip | verdict | failed checks | frames | kp err mean [cm] | "
             + " | ".join(metrics) + " | reasons |",
             "|" + "---|" * (7 + len(metrics))]
    for rank, i in enumerate(order):
        r = reports[i]
        failed = [n for n, c in r.checks.items() if not c.passed]
        cells = []
        for m in metrics:
            c = r.checks.get(m)
            cells.append("–" if c is None else f"{_fmt(c.value)}{'' if c.passed else ' ❌'}")
        kp = _fmt(r.keypoint_error_cm.get("mean")) if r.keypoint_error_cm else "–"
        reasons = "; ".join(r.reasons).replace("|", "/")
        if len(reasons) > 120:
            reasons = reasons[:117] + "..."
        lines.append(f"| {rank} | {r.clip} | {r.verdict} | {', '.join(failed) or '–'} | {r.frames} | "
                     f"{kp} | " + " | ".join(cells) + f" | {reasons} |")
    return "\n".join(lines) + "\n"


def record_dataset_summary(path_rrd: str | os.PathLike[str], reports: Sequence[ClipReport], *,
                           app_id: str = "gbc_mj_summary") -> Path:
    """Write a dataset-level recording: a severity-sorted table, per-metric series and bar charts over clips.

    The ``clip`` sequence timeline indexes clips by severity rank (0 = worst), so scrubbing it walks from the
    worst clip to the best; ``summary/clips`` logs each clip's name and verdict at its rank.

    Args:
        path_rrd: output ``.rrd`` file (written atomically).
        reports: one report per clip.

    Returns:
        The written path.
    """
    path = Path(path_rrd)
    reports = list(reports)
    order = severity_order(reports)
    metrics = _metric_names(reports)
    views: list[Any] = [rrb.BarChartView(origin=f"/summary/bars/{entity_name(m)}", name=m) for m in metrics]
    blueprint = rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(rrb.TextDocumentView(origin="/summary/table", name="Clips, worst first"),
                     rrb.TextLogView(origin="/summary/clips", name="Clip by rank"), row_shares=[3, 1]),
        rrb.Vertical(rrb.BarChartView(origin="/summary/bars/verdicts", name="accepted / rejected / failed"),
                     rrb.Grid(*views) if views else rrb.TimeSeriesView(origin="/summary/metrics"),
                     rrb.TimeSeriesView(origin="/summary/metrics", name="Metric by clip rank"),
                     row_shares=[1, 3, 2]),
        column_shares=[3, 2]))
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(app_id, send_properties=False)
        rec.save(tmp, default_blueprint=blueprint)
        try:
            table = rr.TextDocument(summary_markdown(reports), media_type=rr.MediaType.MARKDOWN)
            rec.log("summary/table", table, static=True)
            counts = [sum(r.verdict == v for r in reports) for v in ("accepted", "rejected", "failed")]
            rec.log("summary/bars/verdicts", rr.BarChart(np.asarray(counts, np.float64)), static=True)
            if reports:
                ranks = np.arange(len(order))
                idx = [rr.TimeColumn(TIMELINE_CLIP, sequence=ranks)]
                rec.send_columns("summary/clips", indexes=idx, columns=rr.TextLog.columns(
                    text=[f"#{k} {reports[i].clip}: {reports[i].verdict}"
                          + (f" ({'; '.join(reports[i].reasons)})" if reports[i].reasons else "")
                          for k, i in enumerate(order)],
                    level=[_VERDICT_LEVEL[reports[i].verdict] for i in order]))
                for m in metrics:
                    vals = np.array([reports[i].checks[m].value if m in reports[i].checks else np.nan
                                     for i in order], np.float64)
                    thr = np.array([reports[i].checks[m].threshold if m in reports[i].checks else np.nan
                                    for i in order], np.float64)
                    name = entity_name(m)
                    rec.log(f"summary/bars/{name}", rr.BarChart(np.nan_to_num(vals, nan=0.0, posinf=0.0,
                                                                              neginf=0.0)), static=True)
                    _send_series(rec, f"summary/metrics/{name}", idx, np.column_stack((vals, thr)),
                                 [m, f"{m} threshold"])
        finally:
            rec.flush()
            rec.disconnect()
    return path
