"""The robot in a Rerun recording: entity paths that follow the kinematic tree, the geometry from the
compiled MjModel (built once per model), the per-frame parent-relative transforms that carry it (one chunk
per body), and the chunk helpers the recorders share.

Part of the recorder (:mod:`gbc_mj.viz.rerun_log` documents the whole layout and what each chunk, field and
row costs in the file). Quaternions are wxyz everywhere else in gbc_mj; they become xyzw only here and in
:mod:`gbc_mj.viz.rerun_log`.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Sequence
from typing import Any, NamedTuple

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
from rerun import ComponentColumn

from gbc_mj.robot.model import CompiledRobot
from gbc_mj.transforms import quat_conj, quat_continuity, quat_mul, quat_rotate, quat_rotate_inverse
from gbc_mj.types import ReplayResult

TIMELINE_FRAME = "frame"  # sequence timeline: frame index k
WORLD = "world"
ROBOT = "world/robot"

# Recording deadband of the robot's transforms: a joint angle [rad] (or root coordinate [m], quaternion
# component) is written again when it has left its 1e-3-wide cell; the viewer holds the last value, so every
# drawn frame is within it of the exact pose. The bound that follows (tests/test_rerun_log.py computes it per
# body from the tree): a body's orientation is within the sum of its joints' deadbands (plus 4 asin(1e-3) for
# the free root's quaternion), its position within sum(deadband x lever arm) (+ sqrt(3) mm for the root's
# translation): 8 mm and 0.8 degrees at a G1 hand (root, 3 waist and 7 arm joints), 0.8 mm at 1e-4; a slow
# sway shows 0.9 mm. It drops the rows of still joints. 0 = every frame.
POSE_DEADBAND = 1e-3
_JOINT_AT_ORIGIN_M = 1e-9  # a hinge anchored this close to its body's origin [m] turns about the origin
_FLOOR_HALF_SIZE_M = 5.0  # MuJoCo plane size 0 means infinite; draw 10 m x 10 m
_ENTITY_BAD = re.compile(r"[^A-Za-z0-9_\-.]")


def entity_name(name: str) -> str:
    """A model name made safe as one entity-path part (anything outside ``[A-Za-z0-9_-.]`` becomes ``_``)."""
    return _ENTITY_BAD.sub("_", name) or "_"


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> (..., 4) xyzw (Rerun's order)."""
    q = np.asarray(q)
    return q[..., [1, 2, 3, 0]]


def time_index(frames: np.ndarray) -> list[rr.TimeColumn]:
    """The index of a column: the frame sequence (one timeline only: a second costs ~4 bytes a row)."""
    frames = np.asarray(frames, dtype=np.int64)
    return [rr.TimeColumn(TIMELINE_FRAME, sequence=frames)]


def f32(x: Any) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float32)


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
    v = f32(np.concatenate(verts))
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
    return f32(vn / np.where(n > 0, n, 1.0))


def is_split_hinge(model: mujoco.MjModel, body: int) -> bool:
    """A body whose only joint is a hinge through its origin: its parent-relative pose is a constant frame
    (``body_pos``, ``body_quat``) followed by one rotation about the joint axis, so per frame only the angle
    varies (:func:`log_body_transforms`)."""
    if int(model.body_jntnum[body]) != 1:
        return False
    j = int(model.body_jntadr[body])
    return (int(model.jnt_type[j]) == mujoco.mjtJoint.mjJNT_HINGE
            and float(np.abs(model.jnt_pos[j]).max()) < _JOINT_AT_ORIGIN_M)


def body_frame_paths(model: mujoco.MjModel) -> list[str]:
    """Entity path of every body, nested as the kinematic tree (``world/robot/pelvis/<child>/...``): each
    body's transform is logged relative to its parent, and the body's geometry lives on the same entity.
    Index = body id; body 0 is ``world``."""
    paths = [WORLD]
    seen: set[str] = set()
    for b in range(1, model.nbody):
        parent = int(model.body_parentid[b])
        name = entity_name(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}")
        path = f"{ROBOT if parent == 0 else paths[parent]}/{name}"
        if path in seen:
            path = f"{path}_{b}"
        seen.add(path)
        paths.append(path)
    return paths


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


Sink = rr.RecordingStream | ChunkSink  # where the _log_* helpers write (both have log / send_columns)


class ListColumn:
    """A ready arrow ``ListArray`` (one list per row, None = no value in that row) posing as a component
    column: what ``Chunk.from_columns`` / ``send_columns`` take, built without rerun's per-call conversion."""

    def __init__(self, descriptor: Any, array: Any) -> None:
        self._descriptor, self._array = descriptor, array

    def component_descriptor(self) -> Any:
        return self._descriptor

    def as_arrow_array(self) -> Any:
        return self._array


def component_arrays(*archetypes: Any) -> list[tuple[Any, Any]]:
    """(component descriptor, arrow array) of every component of ``archetypes``: converted once, to be sent
    as :func:`first_row_only` columns of any number of chunks."""
    return [(b.component_descriptor(), b.as_arrow_array()) for arch in archetypes
            for b in arch.as_component_batches()]


def first_row_only(descriptor: Any, values: Any, rows: int) -> ListColumn:
    """A column that holds ``values`` (one batch) in row 0 and nothing (null) in the other ``rows - 1`` rows:
    how data that never changes rides in a per-frame chunk instead of a static chunk of its own (latest-at
    finds row 0 at every frame; a null cell costs ~nothing after compression, a chunk ~1 kB)."""
    n = len(values) if rows else 0
    offsets = np.full(rows + 1, n, dtype=np.int32)
    offsets[0] = 0
    mask = np.ones(rows, bool)
    mask[:1] = False
    return ListColumn(descriptor, pa.ListArray.from_arrays(pa.array(offsets), values, mask=pa.array(mask)))


class RobotGeometry(NamedTuple):
    """The robot's drawing, built once per robot (:func:`robot_geometry`)."""

    chunks: list[Any]  # static chunks: the floor, and bodies without joints (fixed transform + geometry)
    paths: list[str]  # entity path of every body (index = body id)
    drawn: list[int]  # ids of the bodies that have geometry
    animated: list[int]  # the drawn bodies and their ancestors (:func:`animated_bodies`)
    per_frame: dict[int, list[tuple[Any, Any]]]  # jointed body -> its geometry (descriptor, arrow values),
    # sent in row 0 of the body's per-frame transform chunk (:func:`log_body_transforms`)


def robot_geometry(robot: CompiledRobot) -> RobotGeometry:
    """The floor + robot geometry, built once per robot (``robot.derived``) and reused by every clip."""
    return robot.derived.get(_geometry_of)


def _geometry_of(robot: CompiledRobot) -> RobotGeometry:
    return build_robot_geometry(robot.model)


def build_robot_geometry(model: mujoco.MjModel) -> RobotGeometry:
    """The floor and each drawn body's geometry (one batch per primitive kind); bodies without joints get a
    static chunk with their fixed frame (a quaternion only where it is not the identity) and geometry."""
    paths = body_frame_paths(model)
    default = robot_rgba(model)
    sink = ChunkSink()
    by_body: dict[int, list[int]] = {}
    for g in _visible_geoms(model):
        body = int(model.geom_bodyid[g])
        if body == 0:
            if int(model.geom_type[g]) == mujoco.mjtGeom.mjGEOM_PLANE:
                sx, sy = (float(s) if s > 0 else _FLOOR_HALF_SIZE_M for s in model.geom_size[g][:2])
                sink.log(f"{WORLD}/floor", rr.Boxes3D(
                    half_sizes=[[sx, sy, 0.0005]], centers=[model.geom_pos[g] - [0, 0, 0.0005]],
                    colors=[[200, 200, 200, 90]]), static=True)
            continue
        by_body.setdefault(body, []).append(g)
    drawn = sorted(by_body)
    animated = animated_bodies(model, drawn)
    per_frame: dict[int, list[tuple[Any, Any]]] = {}
    for b in animated:
        archetypes = body_geometry(model, by_body[b], default) if b in by_body else []
        if int(model.body_jntnum[b]) > 0:
            per_frame[b] = component_arrays(*archetypes)
            continue
        q = np.asarray(model.body_quat[b], dtype=np.float64)  # welded: its whole pose is constant
        tf = (rr.Transform3D(translation=model.body_pos[b]) if np.allclose(q, [1.0, 0.0, 0.0, 0.0])
              else rr.Transform3D(translation=model.body_pos[b], quaternion=wxyz_to_xyzw(q)))
        sink.log(paths[b], tf, *archetypes, static=True)
    return RobotGeometry(sink.chunks, paths, drawn, animated, per_frame)


def local_body_poses(model: mujoco.MjModel, bodies: Sequence[int], body_pos_w: np.ndarray,
                     body_quat_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each body's pose relative to its parent body (the world's children: world pose).

    Args:
        bodies: body ids (each one's parent must be 0 or also in the model's tree; any id is fine).
        body_pos_w: (T, nbody, 3) world positions [m]; body_quat_w: (T, nbody, 4) wxyz.

    Returns:
        (T, len(bodies), 3) translations [m] and (T, len(bodies), 4) wxyz quaternions.
    """
    b = np.asarray(bodies, dtype=np.int64)
    par = np.asarray(model.body_parentid, dtype=np.int64)[b]
    pos_p, quat_p = body_pos_w[:, par].copy(), body_quat_w[:, par].copy()
    world = par == 0
    pos_p[:, world], quat_p[:, world] = 0.0, (1.0, 0.0, 0.0, 0.0)
    pos = quat_rotate_inverse(quat_p, body_pos_w[:, b] - pos_p)
    return pos, quat_mul(quat_conj(quat_p), body_quat_w[:, b])


def _transform_meta(field: str) -> tuple[Any, Any]:
    """(arrow type, component descriptor) of ``Transform3D:<field>``, as rerun builds them."""
    return _transform_fields()[field]


@functools.cache
def _transform_fields() -> dict[str, tuple[Any, Any]]:
    """Every ``Transform3D`` field's (arrow type, descriptor): a constant of the installed rerun, read once."""
    cols = rr.Transform3D.columns(translation=[[0.0, 0.0, 0.0]], quaternion=[[0.0, 0.0, 0.0, 1.0]],
                                  rotation_axis_angle=rr.RotationAxisAngle(axis=[0, 0, 1], radians=0.0))
    return {str(col.descriptor).rsplit(":", 1)[-1]: (col.component_batch.as_arrow_array().type, col.descriptor)
            for col in cols}


def _axis_angle_array(axes: np.ndarray, angles: np.ndarray) -> Any:
    """``Transform3D:rotation_axis_angle`` arrow array of (R, 3) axes and (R,) angles [rad]."""
    typ, _ = _transform_meta("rotation_axis_angle")
    axis = pa.FixedSizeListArray.from_arrays(pa.array(f32(axes).reshape(-1)), type=typ.field(0).type)
    return pa.StructArray.from_arrays([axis, pa.array(f32(angles))], fields=[typ.field(0), typ.field(1)])


def _vec_array(field: str, values: np.ndarray) -> Any:
    """(R, 3) translations or (R, 4) xyzw quaternions as the arrow array of ``Transform3D:<field>``."""
    typ, _ = _transform_meta(field)
    return pa.FixedSizeListArray.from_arrays(pa.array(f32(values).reshape(-1)), type=typ)


def _unit_lists(field: str, values: Any) -> ListColumn:
    """One value per row: the ``Transform3D:<field>`` column of the arrow array ``values``."""
    _, desc = _transform_meta(field)
    return ListColumn(desc, pa.ListArray.from_arrays(pa.array(np.arange(len(values) + 1, dtype=np.int32)),
                                                     values))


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


def log_body_transforms(rec: Sink, model: mujoco.MjModel, replay: ReplayResult, *, geometry: RobotGeometry,
                        deadband: float = POSE_DEADBAND) -> None:
    """The per-frame transforms of the robot's animated bodies (``geometry.animated``, of the robot's
    :func:`robot_geometry`), each relative to its parent: ONE chunk per body, on the body's own entity, that
    also carries the body's geometry in its first row.

    A split hinge (:func:`is_split_hinge`) gets, in every row, its fixed frame as ``translation`` (and
    ``quaternion`` where ``body_quat`` is not the identity) plus a ``rotation_axis_angle`` about the joint
    axis turned into the parent frame (``body_quat * axis``) by ``qpos - qpos0`` (the angle ``mj_kinematics``
    turns the body by): rerun applies quaternion, then axis-angle, then translation, which is MuJoCo's
    ``pos + quat * R(axis, angle)``. Rerun's transforms take all their parts from the same row, so the
    constant parts repeat (identical bytes, which the file's compression reduces to nearly nothing); per row
    only the angle [float32] varies. Any other jointed body (the free root, ball or multi-joint bodies) gets
    translation + quaternion relative to its parent. A body without joints has no per-frame data (its pose
    and geometry are static). Rows are written where the pose changed by ``deadband``
    (:func:`changed_rows`: [rad] for angles, [m] and quaternion components for the others); 0 = every frame.
    """
    t = replay.num_frames
    bodies = [b for b in geometry.animated if int(model.body_jntnum[b]) > 0]
    if not bodies or t == 0:
        return
    paths, drawing = geometry.paths, geometry.per_frame

    def send(b: int, keep: np.ndarray, columns: list[Any]) -> None:
        columns += [first_row_only(desc, values, keep.size) for desc, values in drawing.get(b, [])]
        rec.send_columns(paths[b], indexes=time_index(keep), columns=columns)

    split = [b for b in bodies if is_split_hinge(model, b)]
    if split:
        jnt = np.asarray(model.body_jntadr)[split]
        adr = np.asarray(model.jnt_qposadr)[jnt]
        angles = np.asarray(replay.qpos[:, adr], dtype=np.float64) - np.asarray(model.qpos0)[adr]  # (T, H)
        keeps = [np.flatnonzero(changed_rows(angles[:, n], deadband)) for n in range(len(split))]
        counts = np.array([k.size for k in keeps])
        body_quat = np.asarray(model.body_quat, dtype=np.float64)[split]
        axes = quat_rotate(body_quat, np.asarray(model.jnt_axis, dtype=np.float64)[jnt])  # in the parent
        rows = np.repeat(np.arange(len(split)), counts)  # one conversion per field for all hinges, sliced
        aa = _axis_angle_array(axes[rows], np.concatenate([angles[k, n] for n, k in enumerate(keeps)]))
        trans = _vec_array("translation", np.asarray(model.body_pos, dtype=np.float64)[split][rows])
        xyzw = wxyz_to_xyzw(body_quat)
        starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
        for n, (b, keep, start) in enumerate(zip(split, keeps, starts, strict=True)):
            sl = slice(int(start), int(start) + keep.size)
            cols = [_unit_lists("translation", trans[sl]), _unit_lists("rotation_axis_angle", aa[sl])]
            if not np.allclose(body_quat[n], [1.0, 0.0, 0.0, 0.0]):  # the fixed frame's rotation, per row
                quat = _vec_array("quaternion", np.repeat(xyzw[n:n + 1], keep.size, axis=0))
                cols.append(_unit_lists("quaternion", quat))
            send(b, keep, cols)
    rest = [b for b in bodies if b not in split]
    if not rest:
        return
    pos, quat_l = local_body_poses(model, rest, replay.body_pos_w, replay.body_quat_w)
    quat_l = quat_continuity(quat_l, axis=0)  # a sign flip is no motion
    for n, b in enumerate(rest):
        keep = np.flatnonzero(changed_rows(np.concatenate((pos[:, n], quat_l[:, n]), axis=1), deadband))
        send(b, keep, [_unit_lists("translation", _vec_array("translation", pos[keep, n])),
                       _unit_lists("quaternion", _vec_array("quaternion", wxyz_to_xyzw(quat_l[keep, n])))])


_ARCHETYPES = {"box": rr.Boxes3D, "ellipsoid": rr.Ellipsoids3D, "capsule": rr.Capsules3D,
               "cylinder": rr.Cylinders3D, "mesh": rr.Mesh3D}  # what each primitive kind is drawn with


def robot_geom_kinds(model: mujoco.MjModel) -> list[str]:
    """The geometry archetypes (``Boxes3D``, ...) the robot's visible geoms are drawn with."""
    found = {_PRIMITIVES[int(model.geom_type[g])] for g in _visible_geoms(model) if model.geom_bodyid[g] > 0}
    return [arch.__name__ for kind, arch in _ARCHETYPES.items() if kind in found]


def robot_style_defaults(rgba: Sequence[int], kinds: Sequence[str] | None = None) -> list[Any]:
    """The 3D view's component defaults for the robot geometry: solid fill and the robot's colour (logged here
    once instead of per geom), for the archetypes in ``kinds`` (None = all; each default is a field of the
    file's chunk index)."""
    color = [tuple(int(v) for v in rgba)]
    return [arch.from_fields(albedo_factor=color) if arch is rr.Mesh3D
            else arch.from_fields(fill_mode="solid", colors=color)
            for arch in _ARCHETYPES.values() if kinds is None or arch.__name__ in kinds]
