"""Rerun recordings for review: one ``.rrd`` per clip, and a dataset summary. The only module importing rerun.

Entity layout of a clip recording (world is right-handed Z-up, metres; quaternions become xyzw only here):

- ``world`` view coordinates, ``world/floor``; the robot as a tree of entities that follows the kinematic
  tree, ``world/robot/pelvis/left_hip_pitch_link/q/left_hip_roll_link/q/...``: each body's transform is
  relative to its parent. A body whose only joint is a hinge through its origin (:func:`is_split_hinge`) has
  its fixed frame (``body_pos``, ``body_quat``) as a static transform on ``<body>`` and the joint as one
  ``rotation_axis_angle`` per frame on ``<body>/q``; other jointed bodies (the free root) get translation +
  quaternion per frame. A body's geoms are static archetypes on its own entity (one batch per primitive kind,
  each geom an instance with its pose; meshes merged with the poses baked in; the robot's colour and the solid
  fill are the 3D view's blueprint defaults, :func:`body_geometry`).
- ``world/human/joints``: the scaled, aligned human skeleton, 22 points per frame; the bones are the keypoint
  connections of the static annotation context on ``world/human``.
- ``world/contacts/sim`` (foot sites, green = simulator contact), ``world/contacts/kinematic`` (floor markers,
  blue = kinematic-rule contact), ``world/contacts/floor_points`` (floor contacts of non-foot geoms),
  ``world/penetration/floor`` and ``world/penetration/self`` (markers whose radius grows with the depth); the
  sparse ones have rows only where something happens (:func:`sparse_rows`).
- ``plots/root`` (root and CoM height), ``plots/floor`` (min floor distance, self-collision depth),
  ``plots/joint_pos/q`` and ``plots/joint_pos/limits``, ``plots/joint_vel/qd`` and
  ``plots/torque_ratio/joints`` (the joints that come within :data:`PER_JOINT_MIN_RATIO` of a limit),
  ``plots/limit_ratios/{max,limit}``, ``plots/contacts/{state,height}``, ``plots/keypoint_error_cm``.
- ``report/summary`` (static markdown) and ``report/events`` (verdict and each check at its worst frame).

Size is what decides the layout (issue 20: <= 4 MB per minute of motion). Each chunk carries its own schema,
and the file's chunk index (the footer ``rerun rrd verify`` needs) is a table of chunks x (entity, component)
fields at ~13 bytes a cell, so both the number of chunks and of fields count; after the file's LZ4 compression
each row costs ~4 bytes of row id, ~4 of index and ~4 per component of list offsets, plus its values (float32
where rerun allows; scalars are float64 by rerun's schema). So every per-frame series is one columnar chunk on
the one :data:`TIMELINE_FRAME` sequence timeline, related series share an entity, constants are static (or
repeat exactly, which compresses to nothing), and the blueprint is small. A clip's chunks are collected by
:class:`ChunkSink` and go to the stream in one ``send_chunks`` call; the static robot geometry and the series
styles are built once per model and reused, and the bulk columns are converted to arrow once and sliced
(rerun's per-call archetype overhead, ~0.2-0.3 ms, dominated a clip's cost). Recordings are written with
``RecordingStream.save`` (never a viewer) into a temporary file that is renamed into place when complete.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Mapping, Sequence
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
# Per-joint velocity and torque-ratio series are kept for the joints whose peak reaches this fraction of their
# limit; the rest stay under half their limit all clip long, which the max-ratio timeline already shows.
# (All 29 G1 joints at 50 fps cost ~0.7 MB per minute each for velocities and torques: over the budget.)
PER_JOINT_MIN_RATIO = 0.5
# Recording deadband: a joint angle [rad] (or root coordinate [m], quaternion component) is written again when
# it has moved by this much; the viewer holds the last value, so every drawn frame is within it of the exact
# pose (1e-4 rad = 0.1 mm at 1 m; a hand at the end of a 7-joint chain is within ~0.5 mm). It drops the rows
# of still joints: 15 % of a walk's, 60-80 % of a stand's or a jump's. 0 = every frame.
POSE_DEADBAND = 1e-4
_JOINT_AT_ORIGIN_M = 1e-9  # a hinge anchored this close to its body's origin [m] turns about the origin
_FLOOR_HALF_SIZE_M = 5.0  # MuJoCo plane size 0 means infinite; draw 10 m x 10 m

_GREEN = (40, 200, 80, 255)
_GREY = (150, 150, 150, 160)
_BLUE = (50, 120, 255, 255)
_BLUE_FAINT = (50, 120, 255, 50)
_RED = (230, 40, 40, 255)
_ORANGE = (255, 150, 0, 255)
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


def _time_index(frames: np.ndarray) -> list[rr.TimeColumn]:
    """The index of a column: the frame sequence (one timeline only: a second costs ~4 bytes a row)."""
    frames = np.asarray(frames, dtype=np.int64)
    return [rr.TimeColumn(TIMELINE_FRAME, sequence=frames)]


def _f32(x: Any) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float32)


def _colors(mask: np.ndarray, on: tuple[int, ...], off: tuple[int, ...]) -> np.ndarray:
    return np.where(np.asarray(mask, bool).reshape(-1, 1), np.array(on, np.uint8), np.array(off, np.uint8))


# -- static robot geometry -----------------------------------------------------------------------------------

_PRIMITIVES = {mujoco.mjtGeom.mjGEOM_BOX: "box", mujoco.mjtGeom.mjGEOM_SPHERE: "ellipsoid",
               mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
               mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder", mujoco.mjtGeom.mjGEOM_MESH: "mesh"}


def robot_rgba(model: mujoco.MjModel) -> tuple[int, ...]:
    """The most common colour (RGBA 0-255) of the robot's visible geoms: given once, as the 3D view's default
    colour in the blueprint, instead of once per geom (each component of each entity costs ~0.5 kB of file
    index); geoms of another colour carry their own."""
    rgba = [tuple(int(v) for v in _rgba255(model, g)) for g in _visible_geoms(model)
            if model.geom_bodyid[g] > 0]
    if not rgba:
        return (128, 128, 128, 255)
    return max(set(rgba), key=rgba.count)


def _rgba255(model: mujoco.MjModel, g: int) -> np.ndarray:
    return (np.clip(model.geom_rgba[g], 0, 1) * 255).astype(np.uint8)


def _visible_geoms(model: mujoco.MjModel) -> list[int]:
    return [g for g in range(model.ngeom) if _rgba255(model, g)[3] > 0
            and (int(model.geom_type[g]) in _PRIMITIVES or model.geom_bodyid[g] == 0)]


def body_geometry(model: mujoco.MjModel, geoms: Sequence[int], default_rgba: Sequence[int]) -> list[Any]:
    """The archetypes drawing ``geoms`` (all of one body) in the body's frame: one per primitive kind, each
    geom an instance placed by its own centre/translation and quaternion; meshes merged into one ``Mesh3D``
    with the geom poses baked into the vertices. Colours only where they differ from ``default_rgba``; the
    solid fill mode is the blueprint's default (see :func:`clip_blueprint`)."""
    kinds: dict[str, list[int]] = {}
    for g in geoms:
        kinds.setdefault(_PRIMITIVES[int(model.geom_type[g])], []).append(g)
    out = [_primitives(model, kind, gs, default_rgba) for kind, gs in kinds.items() if kind != "mesh"]
    if "mesh" in kinds:
        out.append(_merged_mesh(model, kinds["mesh"], default_rgba))
    return out


def _primitives(model: mujoco.MjModel, kind: str, geoms: Sequence[int], default_rgba: Sequence[int]) -> Any:
    """One batch of boxes / ellipsoids / capsules / cylinders, an instance per geom."""
    from gbc_mj.transforms import quat_rotate

    g = np.asarray(geoms)
    size = np.asarray(model.geom_size[g], dtype=np.float64)
    pos = np.asarray(model.geom_pos[g], dtype=np.float64)
    quat = np.asarray(model.geom_quat[g], dtype=np.float64)
    if kind == "capsule":  # Rerun capsules run from (0,0,0) to (0,0,length) in their instance frame
        pos = pos + quat_rotate(quat, np.column_stack((np.zeros((len(g), 2)), -size[:, 1])))
    sphere = np.asarray(model.geom_type[g]) == mujoco.mjtGeom.mjGEOM_SPHERE
    size[sphere] = size[sphere][:, :1]  # a sphere's radius on all three axes
    rgba = np.array([_rgba255(model, k) for k in g])
    pose: dict[str, Any] = {}
    if np.any(pos):
        pose["translations" if kind == "capsule" else "centers"] = pos
    if not np.allclose(quat, [1.0, 0.0, 0.0, 0.0]):
        pose["quaternions"] = wxyz_to_xyzw(quat)
    if np.any(rgba != np.asarray(default_rgba, np.uint8)):
        pose["colors"] = rgba
    if kind == "box":
        return rr.Boxes3D(half_sizes=size, **pose)
    if kind == "ellipsoid":
        return rr.Ellipsoids3D(half_sizes=size, **pose)
    if kind == "capsule":
        return rr.Capsules3D(lengths=2 * size[:, 1], radii=size[:, 0], **pose)
    return rr.Cylinders3D(lengths=2 * size[:, 1], radii=size[:, 0], **pose)


def _merged_mesh(model: mujoco.MjModel, geoms: Sequence[int], default_rgba: Sequence[int]) -> Any:
    """The mesh geoms of one body as one ``Mesh3D`` in the body frame (vertex colours only if needed)."""
    from gbc_mj.transforms import quat_rotate

    verts, faces, colors = [], [], []
    n = 0
    for g in geoms:
        m = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        fa, fn = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        local = np.asarray(model.mesh_vert[va:va + vn], dtype=np.float64)
        quat = np.broadcast_to(np.asarray(model.geom_quat[g], dtype=np.float64), (vn, 4))
        verts.append(quat_rotate(quat, local) + model.geom_pos[g])
        faces.append(np.asarray(model.mesh_face[fa:fa + fn], dtype=np.int64) + n)
        colors.append(np.tile(_rgba255(model, g), (vn, 1)))
        n += vn
    v = _f32(np.concatenate(verts))
    f = np.ascontiguousarray(np.concatenate(faces), dtype=np.uint32)
    c = np.concatenate(colors)
    return rr.Mesh3D(vertex_positions=v, triangle_indices=f, vertex_normals=_vertex_normals(v, f),
                     vertex_colors=c if np.any(c != np.asarray(default_rgba, np.uint8)) else None)


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (V, 3) float32, so meshes are shaded."""
    tri = verts[faces]
    fnorm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(verts)
    for k in range(3):
        np.add.at(vn, faces[:, k], fnorm)
    n = np.linalg.norm(vn, axis=1, keepdims=True)
    return _f32(vn / np.where(n > 0, n, 1.0))


HINGE_CHILD = "q"  # single-hinge body: ``<body>`` holds its fixed frame, ``<body>/q`` the joint rotation


def is_split_hinge(model: mujoco.MjModel, body: int) -> bool:
    """A body whose only joint is a hinge through its origin: its parent-relative pose is a constant frame
    (``body_pos``, ``body_quat``, logged once) followed by one rotation about the joint axis (per frame)."""
    if int(model.body_jntnum[body]) != 1:
        return False
    j = int(model.body_jntadr[body])
    return (int(model.jnt_type[j]) == mujoco.mjtJoint.mjJNT_HINGE
            and float(np.abs(model.jnt_pos[j]).max()) < _JOINT_AT_ORIGIN_M)


def body_frame_paths(model: mujoco.MjModel) -> list[str]:
    """Entity path of every body's frame, nested as the kinematic tree (``world/robot/pelvis/<child>/q/...``):
    each body's transform is logged relative to its parent. Index = body id; body 0 is ``world``."""
    frames = [WORLD]
    content = [WORLD]
    seen: set[str] = set()
    for b in range(1, model.nbody):
        parent = int(model.body_parentid[b])
        name = entity_name(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}")
        path = f"{ROBOT if parent == 0 else content[parent]}/{name}"
        if path in seen:
            path = f"{path}_{b}"
        seen.add(path)
        frames.append(path)
        content.append(f"{path}/{HINGE_CHILD}" if is_split_hinge(model, b) else path)
    return frames


def body_entity_paths(model: mujoco.MjModel) -> list[str]:
    """Entity path under which each body's geometry and child bodies live (index = body id): the body's frame
    path, or ``<frame>/q`` for a split hinge (:func:`is_split_hinge`)."""
    return [f"{p}/{HINGE_CHILD}" if b and is_split_hinge(model, b) else p
            for b, p in enumerate(body_frame_paths(model))]


def animated_bodies(model: mujoco.MjModel, drawn: Sequence[int]) -> list[int]:
    """The drawn bodies and every ancestor of one (a nested transform needs its parents), in id order."""
    keep: set[int] = set()
    for body in drawn:
        b = int(body)
        while b > 0 and b not in keep:
            keep.add(b)
            b = int(model.body_parentid[b])
    return sorted(keep)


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


def _build_robot_geometry(rec: Any, model: mujoco.MjModel) -> tuple[list[str], list[int]]:
    """Static chunks: the floor, each drawn body's geometry on its entity, and the fixed frames of the split
    hinges and welded bodies (a quaternion only where it is not the identity). One chunk per entity."""
    paths, frames = body_entity_paths(model), body_frame_paths(model)
    default = robot_rgba(model)
    per_entity: dict[str, list[Any]] = {}
    by_body: dict[int, list[int]] = {}
    for g in _visible_geoms(model):
        body = int(model.geom_bodyid[g])
        if body == 0:
            if int(model.geom_type[g]) == mujoco.mjtGeom.mjGEOM_PLANE:
                sx, sy = (float(s) if s > 0 else _FLOOR_HALF_SIZE_M for s in model.geom_size[g][:2])
                per_entity.setdefault(f"{WORLD}/floor", []).append(rr.Boxes3D(
                    half_sizes=[[sx, sy, 0.0005]], centers=[model.geom_pos[g] - [0, 0, 0.0005]],
                    colors=[[200, 200, 200, 90]]))
            continue
        by_body.setdefault(body, []).append(g)
    for body, geoms in by_body.items():
        per_entity.setdefault(paths[body], []).extend(body_geometry(model, geoms, default))
    drawn = sorted(by_body)
    for b in animated_bodies(model, drawn):
        if int(model.body_jntnum[b]) == 0 or is_split_hinge(model, b):  # the constant part of its pose
            q = np.asarray(model.body_quat[b], dtype=np.float64)
            tf = (rr.Transform3D(translation=model.body_pos[b]) if np.allclose(q, [1.0, 0.0, 0.0, 0.0])
                  else rr.Transform3D(translation=model.body_pos[b], quaternion=wxyz_to_xyzw(q)))
            per_entity.setdefault(frames[b], []).insert(0, tf)
    for path, archetypes in per_entity.items():
        rec.log(path, *archetypes, static=True)
    return paths, drawn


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
        rec.save(tmp, default_blueprint=clip_blueprint(with_torques=torques is not None,
                                                        robot_color=robot_rgba(robot.model)))
        try:
            geometry, body_paths, drawn = robot_geometry_chunks(robot.model)
            sink = ChunkSink()  # everything per clip goes out in one send_chunks call
            sink.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            sink.chunks.extend(geometry)
            _log_body_transforms(sink, robot.model, animated_bodies(robot.model, drawn), replay)
            if human_pos_w is not None:
                _log_human(sink, np.asarray(human_pos_w))
            _log_contacts(sink, robot, motion, replay, body_paths)
            _log_series(sink, robot, motion, replay, torques)
            if report is not None:
                _log_report(sink, report)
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


def local_body_poses(model: mujoco.MjModel, bodies: Sequence[int], body_pos_w: np.ndarray,
                     body_quat_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each body's pose relative to its parent body (the world's children: world pose).

    Args:
        bodies: body ids (each one's parent must be 0 or also in the model's tree; any id is fine).
        body_pos_w: (T, nbody, 3) world positions [m]; body_quat_w: (T, nbody, 4) wxyz.

    Returns:
        (T, len(bodies), 3) translations [m] and (T, len(bodies), 4) wxyz quaternions.
    """
    from gbc_mj.transforms import quat_conj, quat_mul, quat_rotate_inverse

    b = np.asarray(bodies, dtype=np.int64)
    par = np.asarray(model.body_parentid, dtype=np.int64)[b]
    pos_p, quat_p = body_pos_w[:, par].copy(), body_quat_w[:, par].copy()
    world = par == 0
    pos_p[:, world], quat_p[:, world] = 0.0, (1.0, 0.0, 0.0, 0.0)
    pos = quat_rotate_inverse(quat_p, body_pos_w[:, b] - pos_p)
    return pos, quat_mul(quat_conj(quat_p), body_quat_w[:, b])


def _axis_angle_array(axes: np.ndarray, angles: np.ndarray) -> Any:
    """``Transform3D:rotation_axis_angle`` arrow array of (R, 3) axes and (R,) angles [rad]."""
    typ, _ = _axis_angle_meta()
    axis = pa.FixedSizeListArray.from_arrays(pa.array(_f32(axes).reshape(-1)), type=typ.field(0).type)
    return pa.StructArray.from_arrays([axis, pa.array(_f32(angles))], fields=[typ.field(0), typ.field(1)])


_AXIS_ANGLE: list[Any] = []


def _axis_angle_meta() -> tuple[Any, Any]:
    """(arrow type, component descriptor) of ``Transform3D:rotation_axis_angle``, taken from rerun once."""
    if not _AXIS_ANGLE:
        col = next(iter(rr.Transform3D.columns(rotation_axis_angle=rr.RotationAxisAngle(axis=[0, 0, 1],
                                                                                        radians=0.0))))
        _AXIS_ANGLE.extend((col.component_batch.as_arrow_array().type, col.descriptor))
    return _AXIS_ANGLE[0], _AXIS_ANGLE[1]


def changed_rows(x: np.ndarray, step: float) -> np.ndarray:
    """(T,) mask of the rows a latest-at stream needs so that every frame shows a value within ``step`` of the
    exact one in each component: row 0, and every row whose value left the ``step``-wide cell of the row
    before. ``step`` 0 keeps every row.

    Args:
        x: (T,) or (T, D) values.
    """
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    keep = np.ones(x.shape[0], bool)
    if step > 0 and x.shape[0] > 1:
        cell = np.floor(x / step)
        keep[1:] = (cell[1:] != cell[:-1]).any(axis=1)
    return keep


def _log_body_transforms(rec: _Sink, model: mujoco.MjModel, bodies: Sequence[int],
                         replay: ReplayResult, *, deadband: float = POSE_DEADBAND) -> None:
    """The per-frame transforms of the animated bodies, each relative to its parent, one column per entity.

    A split hinge (:func:`is_split_hinge`) gets a ``rotation_axis_angle`` on ``<body>/q`` (its fixed frame is
    static, in the geometry chunks): the joint axis and ``qpos - qpos0`` (the angle ``mj_kinematics`` turns
    the body by), so per row only the angle [float32] varies. A body without joints has no per-frame data.
    Any other body (the free root, ball or multi-joint bodies) gets translation + quaternion relative to its
    parent on its frame entity. Rows are written where the pose changed by ``deadband`` (:func:`changed_rows`:
    [rad] for angles, [m] and quaternion components for the others); 0 = every frame.
    """
    from gbc_mj.transforms import quat_continuity

    t = replay.num_frames
    bodies = [b for b in bodies if int(model.body_jntnum[b]) > 0]
    if not bodies or t == 0:
        return
    frames, content = body_frame_paths(model), body_entity_paths(model)
    split = [b for b in bodies if is_split_hinge(model, b)]
    if split:
        jnt = np.asarray(model.body_jntadr)[split]
        adr = np.asarray(model.jnt_qposadr)[jnt]
        angles = np.asarray(replay.qpos[:, adr], dtype=np.float64) - np.asarray(model.qpos0)[adr]  # (T, H)
        keeps = [np.flatnonzero(changed_rows(angles[:, n], deadband)) for n in range(len(split))]
        counts = np.array([k.size for k in keeps])
        arr = _axis_angle_array(np.repeat(np.asarray(model.jnt_axis)[jnt], counts, axis=0),  # one conversion,
                                np.concatenate([angles[k, n] for n, k in enumerate(keeps)]))  # then slices
        _, desc = _axis_angle_meta()
        starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
        for b, keep, start in zip(split, keeps, starts, strict=True):
            column = ComponentColumn(desc, _ArrowBatch(desc, arr.slice(int(start), keep.size)))
            rec.send_columns(content[b], indexes=_time_index(keep), columns=[column])
    rest = [b for b in bodies if b not in split]
    if not rest:
        return
    pos, quat = local_body_poses(model, rest, replay.body_pos_w, replay.body_quat_w)
    quat = quat_continuity(quat, axis=0)  # a sign flip is no motion
    for n, b in enumerate(rest):
        keep = np.flatnonzero(changed_rows(np.concatenate((pos[:, n], quat[:, n]), axis=1), deadband))
        cols = rr.Transform3D.columns(translation=_f32(pos[keep, n]),
                                      quaternion=_f32(wxyz_to_xyzw(quat[keep, n])))
        rec.send_columns(frames[b], indexes=_time_index(keep), columns=cols)


def _log_human(rec: _Sink, human_pos_w: np.ndarray) -> None:
    """The skeleton as one ``Points3D`` entity: per row only the 22 joint positions (a row where any joint
    moved by :data:`POSE_DEADBAND`); the bones are the keypoint connections of a static annotation context
    (drawn by the viewer between the points)."""
    t = human_pos_w.shape[0]
    bones = [(p, j) for j, p in enumerate(BODY_PARENTS) if p >= 0]
    rec.log(HUMAN, rr.AnnotationContext([rr.ClassDescription(
        info=rr.AnnotationInfo(id=0, label="human", color=_HUMAN_COLOR),
        keypoint_annotations=[rr.AnnotationInfo(id=j, label=n) for j, n in enumerate(BODY_JOINT_NAMES)],
        keypoint_connections=bones)]), static=True)
    joints = rr.Points3D.from_fields(radii=_HUMAN_JOINT_RADIUS_M, colors=_HUMAN_COLOR, class_ids=0,
                                     keypoint_ids=np.arange(len(BODY_JOINT_NAMES)), show_labels=False)
    rec.log(f"{HUMAN}/joints", joints, static=True)
    keep = np.flatnonzero(changed_rows(human_pos_w.reshape(t, -1), POSE_DEADBAND))  # [m], as the robot's
    rec.send_columns(f"{HUMAN}/joints", indexes=_time_index(keep),
                     columns=rr.Points3D.columns(positions=_f32(human_pos_w[keep].reshape(-1, 3))).partition(
                         np.full(keep.size, human_pos_w.shape[1])))


def _log_contacts(rec: _Sink, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
                  body_paths: list[str]) -> None:
    t = replay.num_frames
    idx = _time_index(np.arange(t))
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
    # Robot-floor contacts of geoms other than the feet (a knee or hand on the floor: the feet have their
    # markers above), and every penetrating contact as a marker sized by its depth.
    frame = replay.contact_frame
    order = np.flatnonzero((frame >= 0) & (frame < t))
    order = order[np.argsort(frame[order], kind="stable")]
    frame, pos, dist, foot = frame[order], replay.contact_pos_w[order], replay.contact_dist[order], \
        replay.contact_foot[order]
    other = foot < 0
    rec.log(f"{WORLD}/contacts/floor_points", rr.Points3D.from_fields(radii=_FLOOR_POINT_RADIUS_M,
                                                                      colors=_ORANGE), static=True)
    _send_sparse(rec, f"{WORLD}/contacts/floor_points", t, frame[other],
                 rr.Points3D.columns(positions=_f32(pos[other])))
    pen = dist < 0
    depth = -dist[pen]
    _send_sparse(rec, f"{WORLD}/penetration/floor", t, frame[pen], rr.Points3D.columns(
        positions=_f32(pos[pen]), colors=_colors(foot[pen] >= 0, _ORANGE, _RED),
        radii=_f32(np.minimum(_PEN_RADIUS_BASE_M + _PEN_RADIUS_GAIN * depth, _PEN_RADIUS_MAX_M))))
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
    body_name = [entity_name(mujoco.mj_id2name(robot.model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}")
                 for b in range(robot.model.nbody)]
    names = [f"{body_name[a]} / {body_name[b]}"
             for a, b in (replay.self_collision_pair[k] if replay.self_collision_pair is not None else [])]
    cols = rr.Points3D.columns(
        positions=_f32(mid), colors=np.tile(np.array(_RED, np.uint8), (k.size, 1)),
        radii=_f32(np.minimum(_PEN_RADIUS_BASE_M + _PEN_RADIUS_GAIN * depth_self[k], _PEN_RADIUS_MAX_M)),
        labels=names if names else None)
    _send_sparse(rec, f"{WORLD}/penetration/self", t, k, cols)


def sparse_rows(frames: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """The rows of a sparse per-frame point set: every frame with points, plus an empty row at frame 0 and at
    the first frame after each run of frames with points (so latest-at shows nothing there, not stale points).

    Args:
        frames: (C,) sorted frame index of each point; t: frame count.

    Returns:
        (row frames, points per row), both (R,) int64.
    """
    frames = np.asarray(frames, dtype=np.int64)
    counts = np.bincount(frames, minlength=t)[:t] if frames.size else np.zeros(t, np.int64)
    has = counts > 0
    keep = has.copy()
    keep[0] = True
    keep[1:] |= has[:-1] & ~has[1:]
    rows = np.flatnonzero(keep)
    return rows, counts[rows].astype(np.int64)


def _send_sparse(rec: _Sink, path: str, t: int, frames: np.ndarray, columns: Any) -> None:
    rows, counts = sparse_rows(frames, t)
    rec.send_columns(path, indexes=_time_index(rows), columns=columns.partition(counts))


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


def _near_limit(ratio_max: np.ndarray) -> np.ndarray:
    """Indices of the joints whose peak |value| / limit reaches :data:`PER_JOINT_MIN_RATIO`."""
    return np.flatnonzero(ratio_max >= PER_JOINT_MIN_RATIO)


def _log_series(rec: _Sink, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
                torques: np.ndarray | None) -> None:
    """The metric timelines. Each entity is one multi-series ``Scalars`` column: a row per frame costs ~12
    bytes of row id, index and offsets after compression, whatever its width, so related series share one."""
    t = replay.num_frames
    idx = _time_index(np.arange(t))
    ends = _time_index(np.array([0, t - 1]))  # constant lines: a 2-row series (first, last frame)
    root = replay.body_pos_w[:, robot.root_body_id]
    _send_series(rec, f"{PLOTS}/root", idx, np.column_stack((root[:, 2], replay.com_pos_w[:, 2])),
                 ["root z [m]", "CoM z [m]"])
    floor = np.column_stack((replay.min_floor_dist, replay.self_collision_depth))
    _send_series(rec, f"{PLOTS}/floor", idx, floor, ["min floor distance [m]", "self-collision depth [m]"],
                 [_BLUE, _RED])
    q = motion.joint_pos
    qd = finite_difference(q, motion.dt)
    lim = np.asarray(robot.joint_limits, dtype=np.float64)
    vlim = np.asarray(robot.velocity_limits, dtype=np.float64)
    eff = np.asarray(robot.effort_limits, dtype=np.float64)
    names = list(robot.dof_names)
    colors = [_PALETTE[k % len(_PALETTE)] for k in range(len(names))]
    _send_series(rec, f"{PLOTS}/joint_pos/q", idx, q, [f"{n} [rad]" for n in names], colors)
    lohi = lim.T.reshape(-1)  # lo of every joint, then hi of every joint, drawn faint in the joint's colour
    _send_series(rec, f"{PLOTS}/joint_pos/limits", ends, np.stack((lohi, lohi)),
                 [f"{n} lo" for n in names] + [f"{n} hi" for n in names], [(*c[:3], 110) for c in colors] * 2)
    ratio_names = ["1 = limit"]
    ratio_cols: list[np.ndarray] = []
    vknown = np.flatnonzero(np.isfinite(vlim) & (vlim > 0))
    if vknown.size:
        vratio = np.abs(qd[:, vknown]) / vlim[vknown]
        ratio_cols.append(vratio.max(axis=1))
        ratio_names.append("max |qd| / velocity limit")
        unknown = np.setdiff1d(np.arange(len(names)), vknown)  # no limit: no way to call them far from it
        shown = np.union1d(vknown[_near_limit(vratio.max(axis=0))], unknown)
    else:
        shown = np.arange(len(names))
    if shown.size:
        _send_series(rec, f"{PLOTS}/joint_vel/qd", idx, qd[:, shown], [f"{names[j]} [rad/s]" for j in shown])
    if torques is not None:
        known = np.flatnonzero(np.isfinite(eff) & (eff > 0))
        if known.size:
            ratio = np.abs(np.asarray(torques, np.float64)[:, known]) / eff[known]
            near = _near_limit(ratio.max(axis=0))
            if near.size:
                _send_series(rec, f"{PLOTS}/torque_ratio/joints", idx, ratio[:, near],
                             [f"{names[known[j]]} |tau| / limit" for j in near])
            ratio_cols.append(ratio.max(axis=1))
            ratio_names.append("max |tau| / effort limit")
    if ratio_cols:
        _send_series(rec, f"{PLOTS}/limit_ratios/max", idx, np.column_stack(ratio_cols), ratio_names[1:],
                     [_ORANGE, _RED][:len(ratio_cols)])
        _send_series(rec, f"{PLOTS}/limit_ratios/limit", ends, np.ones(2), ratio_names[:1], [_LIMIT_COLOR])
    _log_contact_series(rec, robot, motion, replay, idx)
    if motion.keypoint_error_m is not None:
        _send_series(rec, f"{PLOTS}/keypoint_error_cm", idx, 100.0 * motion.keypoint_error_m.mean(axis=1),
                     ["mean keypoint error [cm]"])


def _log_contact_series(rec: _Sink, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
                        idx: list[rr.TimeColumn]) -> None:
    """Per foot: simulator and kinematic contact state (one entity), floor distance (another)."""
    f = replay.foot_pos_w.shape[1]
    if f:
        feet = [robot.foot_names[i] if i < len(robot.foot_names) else f"foot_{i}" for i in range(f)]
        kin = motion.foot_contact is not None and motion.foot_contact.shape[1] == f
        cols, labels, cc = [], [], []
        for i, foot in enumerate(feet):
            cols.append(replay.foot_contact_sim[:, i].astype(np.float64))
            labels.append(f"{foot} sim")
            cc.append(_PALETTE[(2 * i) % len(_PALETTE)])
            if kin:
                cols.append(motion.foot_contact[:, i].astype(np.float64) * 0.9)  # 0.9: both lines visible
                labels.append(f"{foot} kinematic (x0.9)")
                cc.append(_PALETTE[(2 * i + 1) % len(_PALETTE)])
        _send_series(rec, f"{PLOTS}/contacts/state", idx, np.column_stack(cols), labels, cc)
        _send_series(rec, f"{PLOTS}/contacts/height", idx, replay.foot_floor_dist,
                     [f"{foot} floor distance [m]" for foot in feet])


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


def _log_report(rec: _Sink, report: ClipReport) -> None:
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
    rec.send_columns(f"{REPORT}/events", indexes=_time_index(np.asarray(frames)[order]),
                     columns=rr.TextLog.columns(text=[texts[i] for i in order],
                                                level=[levels[i] for i in order]))


def robot_style_defaults(rgba: Sequence[int]) -> list[Any]:
    """The 3D view's component defaults for the robot geometry: solid fill and the robot's colour (logged here
    once instead of per geom)."""
    color = [tuple(int(v) for v in rgba)]
    return [rr.Boxes3D.from_fields(fill_mode="solid", colors=color),
            rr.Ellipsoids3D.from_fields(fill_mode="solid", colors=color),
            rr.Capsules3D.from_fields(fill_mode="solid", colors=color),
            rr.Cylinders3D.from_fields(fill_mode="solid", colors=color),
            rr.Mesh3D.from_fields(albedo_factor=color)]


def clip_blueprint(with_torques: bool = True,
                   robot_color: Sequence[int] = (128, 128, 128, 255)) -> rrb.Blueprint:
    """The default layout: the 3D scene over the events, the time series in tabs, the report on the right.

    Kept small on purpose (every view is two chunks, with their fields in the file's chunk index), so three
    tabs group the series: joint angles vs limits; velocities and limit ratios (per-joint velocities and
    torque ratios of the joints near a limit, the max ratios); contacts, floor distance, root/CoM height and
    keypoint error.

    Args:
        with_torques: show the per-joint torque-ratio series in the limits tab.
        robot_color: RGBA 0-255 of the robot's geoms (:func:`robot_rgba`): the 3D view's default colour.
    """
    limits = [f"/{PLOTS}/limit_ratios/**", f"/{PLOTS}/joint_vel/**"] + (
        [f"/{PLOTS}/torque_ratio/**"] if with_torques else [])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin=f"/{WORLD}", name="Robot, human, contacts (Z up)",
                                  defaults=robot_style_defaults(robot_color)),
                rrb.TextLogView(origin=f"/{REPORT}/events", name="Verdict and checks"),
                row_shares=[3, 1]),
            rrb.Tabs(
                rrb.TimeSeriesView(origin=f"/{PLOTS}/joint_pos", name="Joint angles vs limits"),
                rrb.TimeSeriesView(origin=f"/{PLOTS}", name="Velocities and limit ratios", contents=limits),
                rrb.TimeSeriesView(origin=f"/{PLOTS}", name="Contacts, floor, root, keypoints",
                                   contents=[f"/{PLOTS}/contacts/**", f"/{PLOTS}/floor", f"/{PLOTS}/root",
                                             f"/{PLOTS}/keypoint_error_cm"])),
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


def summary_markdown(reports: Sequence[ClipReport], recordings: Mapping[str, str] | None = None) -> str:
    """A markdown table with one row per clip, worst first, and one column per check value (❌ = failed).

    Args:
        recordings: clip -> its recording's path relative to the summary (a link in the ``recording`` column;
            "–" for a clip without one).
    """
    recordings = recordings or {}
    order = severity_order(reports)
    metrics = _metric_names(reports)
    counts = {v: sum(r.verdict == v for r in reports) for v in ("accepted", "rejected", "failed")}
    lines = [f"# Dataset summary: {len(reports)} clips", "",
             " · ".join(f"{k} {v}" for k, v in counts.items()), "",
             "| rank | clip | verdict | recording | failed checks | frames | kp err mean [cm] | "
             + " | ".join(metrics) + " | reasons |",
             "|" + "---|" * (8 + len(metrics))]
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
        rrd = recordings.get(r.clip)
        link = f"[{rrd}]({rrd})" if rrd else "–"
        lines.append(f"| {rank} | {r.clip} | {r.verdict} | {link} | {', '.join(failed) or '–'} | "
                     f"{r.frames} | "
                     f"{kp} | " + " | ".join(cells) + f" | {reasons} |")
    return "\n".join(lines) + "\n"


def record_dataset_summary(path_rrd: str | os.PathLike[str], reports: Sequence[ClipReport], *,
                           recordings: Mapping[str, str] | None = None,
                           app_id: str = "gbc_mj_summary") -> Path:
    """Write a dataset-level recording: a severity-sorted table, per-metric series and bar charts over clips.

    The ``clip`` sequence timeline indexes clips by severity rank (0 = worst), so scrubbing it walks from the
    worst clip to the best; ``summary/clips`` logs each clip's name and verdict at its rank.

    Args:
        path_rrd: output ``.rrd`` file (written atomically).
        reports: one report per clip: the whole dataset, recorded or not.
        recordings: clip -> its ``.rrd`` relative to ``path_rrd``'s folder (the table links it, the clip log
            names it); clips without one are listed all the same.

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
            recordings = dict(recordings or {})
            table = rr.TextDocument(summary_markdown(reports, recordings), media_type=rr.MediaType.MARKDOWN)
            rec.log("summary/table", table, static=True)
            counts = [sum(r.verdict == v for r in reports) for v in ("accepted", "rejected", "failed")]
            rec.log("summary/bars/verdicts", rr.BarChart(np.asarray(counts, np.float64)), static=True)
            if reports:
                ranks = np.arange(len(order))
                idx = [rr.TimeColumn(TIMELINE_CLIP, sequence=ranks)]
                rec.send_columns("summary/clips", indexes=idx, columns=rr.TextLog.columns(
                    text=[f"#{k} {reports[i].clip}: {reports[i].verdict}"
                          + (f" ({'; '.join(reports[i].reasons)})" if reports[i].reasons else "")
                          + (f" -> {recordings[reports[i].clip]}" if reports[i].clip in recordings else "")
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
