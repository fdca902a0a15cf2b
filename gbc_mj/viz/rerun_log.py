"""Rerun recordings for review: one ``.rrd`` per clip and a dataset summary (rerun: here and in rerun_robot).

Entity layout of a clip recording (world is right-handed Z-up, metres; quaternions become xyzw only here):

- ``world`` view coordinates, ``world/floor``; the robot as a tree of entities that follows the kinematic
  tree, ``world/robot/pelvis/left_hip_pitch_link/left_hip_roll_link/...``, one entity per body that holds
  both its transform (relative to its parent) and its geometry. A body whose only joint is a hinge through
  its origin (:func:`is_split_hinge`) gets, per row, its fixed frame (``translation`` = ``body_pos``,
  ``quaternion`` = ``body_quat`` where that is not the identity) and the joint as a ``rotation_axis_angle``
  about the axis in the parent frame; other jointed bodies (the free root) get translation + quaternion. The
  geometry (one batch per primitive kind, each geom an instance with its pose; meshes merged with the poses
  baked in, :func:`body_geometry`) sits in the first row of the same chunk; the robot's colour and the solid
  fill are the 3D view's blueprint defaults. Bodies without joints are static. Every joint moves the robot;
  a transform row is written where the pose left its :data:`POSE_DEADBAND` cell (1e-3 rad: a G1 hand is
  drawn within 8 mm of its exact place, ``rerun_robot.POSE_DEADBAND``).
- ``world/human/joints``: the scaled, aligned human skeleton, 22 points per frame (its style in row 0); the
  bones are the keypoint connections of the static annotation context on ``world/human``.
- ``world/contacts/feet``: per foot a simulator marker at the foot site (green = contact) and a kinematic
  one under it on the floor (blue = kinematic-rule contact), colours written only where a state flips;
  ``world/contacts/floor_points`` (floor contacts of non-foot geoms), ``world/penetration/floor`` and
  ``world/penetration/self`` (markers whose radius grows with the depth): rows only where something happens
  (:func:`sparse_rows`), and no entity at all in a clip where nothing does.
- One multi-series plot entity per time-series tab: ``plots/joint_pos/q``, the angles of the joints that come
  within :data:`JOINT_NEAR_LIMIT_FRACTION` of their range of a limit (:func:`joints_near_limit`), + the
  two-row constant ``plots/joint_pos/limits`` of those joints; ``plots/limits/series`` (max over all joints
  of |q - mid| / half range, |qd| and |tau| ratios to their limits, then the velocities and torque ratios
  of the joints that come within :data:`PER_JOINT_MIN_RATIO` of a limit; + the constant
  ``plots/limits/one``); ``plots/ground`` (sim and kinematic contact state and floor distance per foot, min
  floor distance, self-collision depth, root and CoM height, keypoint error).
- ``report/summary`` (static markdown) and ``report/events`` (verdict and each check at its worst frame).
- No blueprint: the layout (:func:`clip_blueprint`) is written once per dataset, ``blueprint.rbl`` beside
  ``summary.rrd`` (:func:`save_clip_blueprint`, by ``convert --rerun``); the viewer applies it to every
  recording of the same application id (:data:`APP_ID`): ``rerun CLIP.rrd blueprint.rbl``, which is what
  ``gbc-mj view`` runs. The dataset summary keeps its own blueprint inside (another application id).

Size is what decides the layout (issue 20: <= 4 MB per minute of motion); measured on rerun 0.41
(``validation/bench_rerun.py`` reports the split per clip):

- Fixed per file. The footer ``rerun rrd verify`` needs holds an uncompressed arrow schema with one field per
  (entity, component): ~0.5 kB + 2 bytes per character of the entity path each. Each chunk carries its own
  schema: ~1 kB compressed, +~0.2 kB per component. So data that never changes rides in row 0 of the
  entity's per-frame chunk (:func:`first_row_only`: the null cells of the other rows cost nothing after
  compression) instead of a static chunk of its own, an entity's transform and geometry share one chunk,
  related series share an entity, and the blueprint is not in the file at all (it cost ~64 kB: views and
  containers are entities of their own, each with its fields and chunks). What stays fixed, ~214 kB on a
  G1 (``validation/reports/bench_rerun.md`` tables it): the footer's ~138 kB, 154 of its 192 fields (126
  kB) the 30 robot bodies' (68 transform and 86 geometry components), and the chunks' own schemas.
- Per row, after the file's LZ4 compression: ~4 bytes of row id, ~4 of frame index and ~4 of list offsets
  (shared by all components of the row), plus the values. Values that repeat exactly (a body's fixed frame
  and joint axis in every row) cost nearly nothing; float32 positions and angles and rerun's float64 scalars
  do not compress, except float64 scalars rounded to float32 precision (their zero low bytes: ~6 bytes
  instead of 8, :func:`_send_series`). So per frame a robot costs ~17 bytes per moving body (rows are
  written only where the pose moved by :data:`POSE_DEADBAND`, :func:`changed_rows`), the human 22 x 12
  bytes (its deadband :data:`HUMAN_DEADBAND_M`), a scalar ~6.

A clip's chunks are collected by :class:`ChunkSink` and go to the stream in one ``send_chunks`` call; the
robot geometry and the series styles are built once per model and reused, and the bulk columns are
converted to arrow once and sliced (rerun's per-call archetype overhead, ~0.2-0.3 ms, dominated a clip's
cost). Recordings are written with ``RecordingStream.save`` (never a viewer) into a temporary file that is
renamed into place when complete.
"""

from __future__ import annotations

import functools
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from gbc_mj.atomic import atomic_path
from gbc_mj.derivatives import finite_difference
from gbc_mj.errors import ConfigError
from gbc_mj.smpl_joints import BODY_JOINT_NAMES, BODY_PARENTS
from gbc_mj.types import ClipReport, ReplayResult, RobotMotion
from gbc_mj.viz.files import BLUEPRINT_FILE
from gbc_mj.viz.overlay import align_human_to_robot, heading_offset
from gbc_mj.viz.rerun_robot import (
    POSE_DEADBAND,
    ROBOT,
    TIMELINE_FRAME,
    WORLD,
    ChunkSink,
    ListColumn,
    Sink,
    animated_bodies,
    body_frame_paths,
    body_geometry,
    build_robot_geometry,
    changed_rows,
    component_arrays,
    entity_name,
    f32,
    first_row_only,
    is_split_hinge,
    log_body_transforms,
    robot_geom_kinds,
    robot_geometry,
    robot_rgba,
    robot_style_defaults,
    time_index,
    wxyz_to_xyzw,
)

if TYPE_CHECKING:
    from gbc_mj.robot.compile import CompiledRobot

__all__ = [
    # re-exported from gbc_mj.viz.files, .overlay and .rerun_robot (the recording's building blocks)
    "BLUEPRINT_FILE",
    "POSE_DEADBAND",
    "ROBOT",
    "TIMELINE_FRAME",
    "WORLD",
    "ChunkSink",
    "align_human_to_robot",
    "animated_bodies",
    "body_frame_paths",
    "body_geometry",
    "build_robot_geometry",
    "changed_rows",
    "entity_name",
    "heading_offset",
    "is_split_hinge",
    "robot_geometry",
    "robot_rgba",
    "wxyz_to_xyzw",
    # this module's
    "APP_ID",
    "HUMAN",
    "HUMAN_DEADBAND_M",
    "JOINT_NEAR_LIMIT_FRACTION",
    "PER_JOINT_MIN_RATIO",
    "PLOTS",
    "REPORT",
    "TIMELINE_CLIP",
    "clip_blueprint",
    "clip_blueprint_for",
    "has_blueprint",
    "joints_near_limit",
    "record_clip",
    "record_dataset_summary",
    "report_markdown",
    "save_clip_blueprint",
    "severity_order",
    "sparse_rows",
    "summary_markdown",
]

_LOG = logging.getLogger(__name__)

TIMELINE_CLIP = "clip"  # sequence timeline of the dataset summary: rank by severity (0 = worst)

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
# Joint-angle plots are kept for the joints that come within this fraction of their range of a limit at some
# frame (|q - mid| / half range >= 1 - 2 x 0.1 = 0.8); every joint is in the max position-ratio series of the
# limits tab, and the robot in the 3D view moves every joint. (All 29 G1 angles: ~0.5 MB per minute.)
JOINT_NEAR_LIMIT_FRACTION = 0.1
# The human skeleton's deadband [m]: a joint is written again when it has left its 0.1 mm cell.
HUMAN_DEADBAND_M = 1e-4

APP_ID = "gbc_mj"  # application id of the clip recordings and of their blueprint (the viewer pairs them)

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


def _colors(mask: np.ndarray, on: tuple[int, ...], off: tuple[int, ...]) -> np.ndarray:
    return np.where(np.asarray(mask, bool).reshape(-1, 1), np.array(on, np.uint8), np.array(off, np.uint8))


def _first_row(archetype: Any, rows: int) -> list[Any]:
    """The components of ``archetype`` (one batch each) as columns that hold them in row 0 only, so a style
    that never changes rides in the entity's per-frame chunk instead of a static chunk of its own."""
    return [first_row_only(desc, values, rows) for desc, values in component_arrays(archetype)]


def _when_changed(column: Any, per_row: int, rows: int) -> ListColumn:
    """A ``per_row``-instance column (e.g. the colours of ``rr.Points3D.columns``, all ``rows`` rows) kept
    only in the rows where it differs from the row before (row 0 always): null elsewhere, which latest-at
    reads as "unchanged" (a contact state flips a few times a clip; its colours need not repeat per frame)."""
    values = column.component_batch.as_arrow_array()
    flat = values.to_numpy(zero_copy_only=False).reshape(rows, -1)
    keep = np.ones(rows, bool)
    keep[1:] = (flat[1:] != flat[:-1]).any(axis=1)
    offsets = np.concatenate(([0], np.cumsum(np.where(keep, per_row, 0)))).astype(np.int32)
    take = pa.array(np.flatnonzero(np.repeat(keep, per_row)))
    return ListColumn(column.descriptor, pa.ListArray.from_arrays(pa.array(offsets), values.take(take),
                                                                  mask=pa.array(~keep)))


# -- per-clip recording --------------------------------------------------------------------------------------

# human_pos_w (6th) stays positional: gbc_mj.review, tests/test_rerun_log.py, validation/bench_rerun.py pass it so
def record_clip(path_rrd: str | os.PathLike[str], robot: CompiledRobot, motion: RobotMotion,
                replay: ReplayResult, report: ClipReport | None = None, *,
                human_pos_w: np.ndarray | None = None, torques: np.ndarray | None = None, app_id: str = APP_ID,
                embed_blueprint: bool = False, all_joint_plots: bool = False,
                deadband: float = POSE_DEADBAND) -> Path:
    """Write one clip's review recording (no viewer). It carries no blueprint: the layout is the dataset's
    ``blueprint.rbl`` (:func:`save_clip_blueprint`; ``rerun CLIP.rrd blueprint.rbl`` opens both).

    Args:
        path_rrd: output ``.rrd`` file (parents created; written atomically).
        robot: the compiled robot the motion was replayed on.
        motion: the final trajectory (joint angles, contacts, keypoint errors).
        replay: the replay of ``motion`` (body poses, foot sites, floor contacts, self-collision depth).
        report: the clip's check report (summary document and timeline events), or None.
        human_pos_w: (T, 22, 3) human joints, world [m], already scaled and aligned (see
            :func:`align_human_to_robot`), or None.
        torques: (T, N) joint torques [N·m] (inverse dynamics) for the torque-ratio plots, or None.
        app_id: Rerun application id (the blueprint's must be the same).
        embed_blueprint, all_joint_plots, deadband: the layout before the size decisions of issue 20, for
            measuring each one (``validation/bench_rerun.py``): the blueprint inside the file, a joint-angle
            plot for every joint, the robot's transform deadband [rad] (:data:`POSE_DEADBAND`).

    Returns:
        The written path.

    Raises:
        ConfigError: when the arrays do not belong together (frame counts, joint counts, body counts).
    """
    path = Path(path_rrd)
    _check_inputs(robot, motion, replay, human_pos_w, torques)
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(app_id, recording_id=motion.title or None, send_properties=False)
        rec.save(tmp, default_blueprint=clip_blueprint_for(robot.model) if embed_blueprint else None)
        try:
            geometry = robot_geometry(robot)
            sink = ChunkSink()  # everything per clip goes out in one send_chunks call
            sink.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            sink.chunks.extend(geometry.chunks)
            log_body_transforms(sink, robot.model, replay, geometry=geometry, deadband=deadband)
            if human_pos_w is not None:
                _log_human(sink, np.asarray(human_pos_w))
            _log_contacts(sink, robot, motion, replay)
            _log_series(sink, robot, motion, replay, torques, all_joints=all_joint_plots)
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


def _log_human(rec: Sink, human_pos_w: np.ndarray) -> None:
    """The skeleton as one ``Points3D`` entity: per row only the 22 joint positions (a row where any joint
    moved by :data:`HUMAN_DEADBAND_M`); the bones are the keypoint connections of a static annotation context
    (drawn by the viewer between the points)."""
    t = human_pos_w.shape[0]
    bones = [(p, j) for j, p in enumerate(BODY_PARENTS) if p >= 0]
    rec.log(HUMAN, rr.AnnotationContext([rr.ClassDescription(
        info=rr.AnnotationInfo(id=0, label="human", color=_HUMAN_COLOR),
        keypoint_annotations=[rr.AnnotationInfo(id=j, label=n) for j, n in enumerate(BODY_JOINT_NAMES)],
        keypoint_connections=bones)]), static=True)
    joints = rr.Points3D.from_fields(radii=_HUMAN_JOINT_RADIUS_M, colors=_HUMAN_COLOR, class_ids=0,
                                     keypoint_ids=np.arange(len(BODY_JOINT_NAMES)), show_labels=False)
    keep = np.flatnonzero(changed_rows(human_pos_w.reshape(t, -1), HUMAN_DEADBAND_M))  # [m]
    rec.send_columns(f"{HUMAN}/joints", indexes=time_index(keep),
                     columns=[*rr.Points3D.columns(positions=f32(human_pos_w[keep].reshape(-1, 3))).partition(
                         np.full(keep.size, human_pos_w.shape[1])), *_first_row(joints, keep.size)])


def _log_contacts(rec: Sink, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult) -> None:
    t = replay.num_frames
    idx = time_index(np.arange(t))
    f = replay.foot_pos_w.shape[1]
    if f:
        # One entity for the foot markers: the simulator's (green = contact) at the foot sites, then the
        # kinematic rule's (blue) under them on the floor; colours only where a state flips.
        feet = np.asarray(replay.foot_pos_w, np.float64)
        marks, colors, radii = [feet], [_colors(replay.foot_contact_sim.reshape(-1), _GREEN, _GREY)], \
            [np.full(f, _FOOT_RADIUS_M)]
        if motion.foot_contact is not None and motion.foot_contact.shape[1] == f:
            on_floor = feet.copy()
            on_floor[..., 2] = 0.0
            marks.append(on_floor)
            colors.append(_colors(motion.foot_contact.reshape(-1), _BLUE, _BLUE_FAINT))
            radii.append(np.full(f, 1.6 * _FOOT_RADIUS_M))
        n = f * len(marks)
        rgba = np.concatenate([c.reshape(t, f, 4) for c in colors], axis=1).reshape(-1, 4)
        cols = rr.Points3D.columns(positions=f32(np.concatenate(marks, axis=1).reshape(-1, 3)),
                                   colors=rgba).partition(np.full(t, n))
        by_name = {str(c.descriptor).rsplit(":", 1)[-1]: c for c in cols}
        rec.send_columns(f"{WORLD}/contacts/feet", indexes=idx, columns=[
            by_name["positions"], _when_changed(by_name["colors"], n, t),
            *_first_row(rr.Points3D.from_fields(radii=f32(np.concatenate(radii))), t)])
    # Robot-floor contacts of geoms other than the feet (a knee or hand on the floor: the feet have their
    # markers above), and every penetrating contact as a marker sized by its depth.
    frame = replay.contact_frame
    order = np.flatnonzero((frame >= 0) & (frame < t))
    order = order[np.argsort(frame[order], kind="stable")]
    frame, pos, dist, foot = frame[order], replay.contact_pos_w[order], replay.contact_dist[order], \
        replay.contact_foot[order]
    other = foot < 0
    _send_sparse(rec, f"{WORLD}/contacts/floor_points", t, frame[other],
                 rr.Points3D.columns(positions=f32(pos[other])),
                 style=rr.Points3D.from_fields(radii=_FLOOR_POINT_RADIUS_M, colors=_ORANGE))
    pen = dist < 0
    depth = -dist[pen]
    _send_sparse(rec, f"{WORLD}/penetration/floor", t, frame[pen], rr.Points3D.columns(
        positions=f32(pos[pen]), colors=_colors(foot[pen] >= 0, _ORANGE, _RED),
        radii=f32(np.minimum(_PEN_RADIUS_BASE_M + _PEN_RADIUS_GAIN * depth, _PEN_RADIUS_MAX_M))))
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
        positions=f32(mid), colors=np.tile(np.array(_RED, np.uint8), (k.size, 1)),
        radii=f32(np.minimum(_PEN_RADIUS_BASE_M + _PEN_RADIUS_GAIN * depth_self[k], _PEN_RADIUS_MAX_M)),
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


def _send_sparse(rec: Sink, path: str, t: int, frames: np.ndarray, columns: Any, *,
                 style: Any = None) -> None:
    """Sparse per-frame points (:func:`sparse_rows`), with a constant ``style`` archetype in row 0; nothing
    at all (no entity: each costs ~4 kB of chunk schema and file index) when no frame has a point."""
    if len(frames) == 0:
        return
    rows, counts = sparse_rows(frames, t)
    rec.send_columns(path, indexes=time_index(rows), columns=[
        *columns.partition(counts), *([] if style is None else _first_row(style, rows.size))])


@functools.lru_cache(maxsize=512)  # static series-style chunks (a few dozen per robot)
def _style_chunk(path: str, names: tuple[str, ...], colors: tuple[tuple[int, ...], ...] | None) -> Any:
    """The static ``SeriesLines`` chunk of a series: the same for every clip of a robot, built once."""
    tmp = ChunkSink()
    tmp.log(path, rr.SeriesLines(names=list(names), colors=None if colors is None else list(colors)), static=True)
    return tmp.chunks[0]


def _send_series(rec: ChunkSink, path: str, idx: list[rr.TimeColumn], values: np.ndarray,
                 names: Sequence[str], *, colors: Sequence[tuple[int, ...]] | None = None,
                 exact: bool = False) -> None:
    """A (T,) or (T, K) series at ``path``: its static ``SeriesLines`` style, then one ``Scalars`` column.

    Rerun's scalars are float64; unless ``exact``, the values are rounded to float32 precision first
    (relative error <= 6e-8, the robot's transforms' own precision, far below what a plot or its hover
    readout shows): a float64 with float32's mantissa ends in zero bytes, which the file's compression takes
    ~27 % off (full float64 mantissas do not compress at all).

    The style chunk is cached by (path, names, colours) (the same for every clip of a robot) and the scalars
    go straight from the float64 array into arrow (the data ``Scalars.columns`` would build, without its
    per-call archetype overhead).
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    if not exact:
        with np.errstate(over="ignore"):  # beyond float32's range: inf, as rerun would draw it anyway
            values = values.astype(np.float32).astype(np.float64)
    rec.chunks.append(_style_chunk(path, tuple(names), None if colors is None else tuple(tuple(c) for c in colors)))
    width = 1 if values.ndim == 1 else values.shape[1]
    offsets = pa.array(np.arange(values.shape[0] + 1, dtype=np.int32) * width)
    rec.send_columns(path, indexes=idx, columns=[
        ListColumn(_scalars_descriptor(), pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1))))])


@functools.cache
def _scalars_descriptor() -> Any:
    """The ``Scalars:scalars`` component descriptor (taken from rerun itself, once)."""
    return next(iter(rr.Scalars.columns(scalars=np.zeros(1)))).descriptor


def _near_limit(ratio_max: np.ndarray) -> np.ndarray:
    """Indices of the joints whose peak |value| / limit reaches :data:`PER_JOINT_MIN_RATIO`."""
    return np.flatnonzero(ratio_max >= PER_JOINT_MIN_RATIO)


class _Series:
    """Series gathered for one multi-series ``Scalars`` entity: (T,) columns with their names and colours."""

    def __init__(self) -> None:
        self.cols: list[np.ndarray] = []
        self.names: list[str] = []
        self.colors: list[tuple[int, ...]] = []

    def add(self, values: np.ndarray, names: Sequence[str], colors: Sequence[tuple[int, ...]] | None = None,
            ) -> None:
        values = np.asarray(values, dtype=np.float64)
        values = values.reshape(len(values), -1)
        if colors is None:  # the next colours of the palette, so every series of the entity has one
            colors = [_PALETTE[(len(self.colors) + k) % len(_PALETTE)] for k in range(values.shape[1])]
        self.cols.extend(values.T)
        self.names.extend(names)
        self.colors.extend(tuple(c) for c in colors)

    def send(self, rec: ChunkSink, path: str, idx: list[rr.TimeColumn]) -> None:
        if self.cols:
            _send_series(rec, path, idx, np.column_stack(self.cols), self.names, colors=self.colors)


def joints_near_limit(q: np.ndarray, limits: np.ndarray,
                      fraction: float = JOINT_NEAR_LIMIT_FRACTION) -> np.ndarray:
    """Indices of the joints whose angle comes within ``fraction`` of their range of a limit (or beyond it)
    at some frame; a joint without a finite, non-empty range is always among them.

    Args:
        q: (T, N) joint angles [rad]; limits: (N, 2) lower, upper [rad].
    """
    q = np.asarray(q, dtype=np.float64)
    lo, hi = np.asarray(limits, dtype=np.float64).T
    known = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    if q.shape[0] == 0:
        return np.flatnonzero(~known)
    with np.errstate(invalid="ignore"):
        margin = np.minimum(q - lo, hi - q).min(axis=0)  # [rad], < 0 beyond a limit
        near = margin <= fraction * (hi - lo)
    return np.flatnonzero(near | ~known)


def _log_series(rec: ChunkSink, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
                torques: np.ndarray | None, *, all_joints: bool = False) -> None:
    """The metric timelines, one multi-series ``Scalars`` entity per view of the blueprint (a row costs ~12
    bytes of row id, index and offsets after compression whatever its width, and each entity's component
    ~1 kB of file index and chunk schema, so the series of a view share one entity):
    ``plots/joint_pos/q`` (the angles of the joints near a limit, :func:`joints_near_limit`; every joint
    with ``all_joints``) + the constant ``limits`` of those joints, ``plots/limits/series`` (max position,
    velocity and torque ratios over all joints, per-joint velocities and torque ratios of the joints near a
    limit; + the constant ``plots/limits/one``), ``plots/ground`` (contact states, foot floor distances,
    min floor distance, self-collision depth, root and CoM height, keypoint error)."""
    t = replay.num_frames
    idx = time_index(np.arange(t))
    ends = time_index(np.array([0, t - 1]))  # constant lines: a 2-row series (first, last frame)
    q = motion.joint_pos
    qd = finite_difference(q, motion.dt)
    lim = np.asarray(robot.joint_limits, dtype=np.float64)
    vlim = np.asarray(robot.velocity_limits, dtype=np.float64)
    eff = np.asarray(robot.effort_limits, dtype=np.float64)
    names = list(robot.dof_names)
    _joint_pos_series(rec, idx, ends, q, lim=lim, names=names,
                      shown=np.arange(len(names)) if all_joints else joints_near_limit(q, lim))
    ratios, per_joint = _Series(), _Series()
    lo, hi = lim.T
    pknown = np.flatnonzero(np.isfinite(lo) & np.isfinite(hi) & (hi > lo))
    if pknown.size:  # every joint's angle against its range: 1 at a limit, 0.8 within 10 % of the range
        half = 0.5 * (hi[pknown] - lo[pknown])
        pratio = np.abs(q[:, pknown] - (lo[pknown] + half)) / half
        ratios.add(pratio.max(axis=1), ["max |q - mid| / half range"], [_PALETTE[4]])
    vknown = np.flatnonzero(np.isfinite(vlim) & (vlim > 0))
    if vknown.size:
        vratio = np.abs(qd[:, vknown]) / vlim[vknown]
        ratios.add(vratio.max(axis=1), ["max |qd| / velocity limit"], [_ORANGE])
        unknown = np.setdiff1d(np.arange(len(names)), vknown)  # no limit: no way to call them far from it
        shown = np.union1d(vknown[_near_limit(vratio.max(axis=0))], unknown)
    else:
        shown = np.arange(len(names))
    if shown.size:
        per_joint.add(qd[:, shown], [f"{names[j]} [rad/s]" for j in shown])
    if torques is not None:
        known = np.flatnonzero(np.isfinite(eff) & (eff > 0))
        if known.size:
            ratio = np.abs(np.asarray(torques, np.float64)[:, known]) / eff[known]
            near = _near_limit(ratio.max(axis=0))
            if near.size:
                per_joint.add(ratio[:, near], [f"{names[known[j]]} |tau| / limit" for j in near])
            ratios.add(ratio.max(axis=1), ["max |tau| / effort limit"], [_RED])
    if ratios.cols:
        _send_series(rec, f"{PLOTS}/limits/one", ends, np.ones(2), ["1 = limit"], colors=[_LIMIT_COLOR])
    if per_joint.cols:  # after the max ratios, the palette continuing from their colours
        ratios.add(np.column_stack(per_joint.cols), per_joint.names)
    ratios.send(rec, f"{PLOTS}/limits/series", idx)
    ground = _Series()
    _contact_series(ground, robot, motion, replay)
    ground.add(np.column_stack((replay.min_floor_dist, replay.self_collision_depth)),
               ["min floor distance [m]", "self-collision depth [m]"], [_BLUE, _RED])
    root = replay.body_pos_w[:, robot.root_body_id]
    ground.add(np.column_stack((root[:, 2], replay.com_pos_w[:, 2])), ["root z [m]", "CoM z [m]"])
    if motion.keypoint_error_m is not None:
        ground.add(100.0 * motion.keypoint_error_m.mean(axis=1), ["mean keypoint error [cm]"])
    ground.send(rec, f"{PLOTS}/ground", idx)


def _joint_pos_series(rec: ChunkSink, idx: list[rr.TimeColumn], ends: list[rr.TimeColumn], q: np.ndarray, *,
                      lim: np.ndarray, names: Sequence[str], shown: np.ndarray) -> None:
    """``plots/joint_pos/q``: the angles of the ``shown`` joints; ``plots/joint_pos/limits``: their lower and
    upper limits as two-row constants, faint in the joint's colour (nothing when no joint is shown)."""
    if not shown.size:
        return
    colors = [_PALETTE[k % len(_PALETTE)] for k in shown]  # a joint's colour is the same in every clip
    _send_series(rec, f"{PLOTS}/joint_pos/q", idx, q[:, shown], [f"{names[j]} [rad]" for j in shown],
                 colors=colors)
    lohi = lim[shown].T.reshape(-1)  # lo of every shown joint, then hi
    _send_series(rec, f"{PLOTS}/joint_pos/limits", ends, np.stack((lohi, lohi)),
                 [f"{names[j]} lo" for j in shown] + [f"{names[j]} hi" for j in shown],
                 colors=[(*c[:3], 110) for c in colors] * 2)


def _contact_series(out: _Series, robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult) -> None:
    """Per foot: simulator and kinematic contact state, then each foot's floor distance."""
    f = replay.foot_pos_w.shape[1]
    if f:
        feet = [robot.foot_names[i] if i < len(robot.foot_names) else f"foot_{i}" for i in range(f)]
        kin = motion.foot_contact is not None and motion.foot_contact.shape[1] == f
        for i, foot in enumerate(feet):
            out.add(replay.foot_contact_sim[:, i].astype(np.float64), [f"{foot} sim"],
                    [_PALETTE[(2 * i) % len(_PALETTE)]])
            if kin:
                out.add(motion.foot_contact[:, i].astype(np.float64) * 0.9,  # 0.9: both lines visible
                        [f"{foot} kinematic (x0.9)"], [_PALETTE[(2 * i + 1) % len(_PALETTE)]])
        out.add(replay.foot_floor_dist, [f"{foot} floor distance [m]" for foot in feet],
                [_PALETTE[(2 * f + i) % len(_PALETTE)] for i in range(f)])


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


def _log_report(rec: Sink, report: ClipReport) -> None:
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
    rec.send_columns(f"{REPORT}/events", indexes=time_index(np.asarray(frames)[order]),
                     columns=rr.TextLog.columns(text=[texts[i] for i in order],
                                                level=[levels[i] for i in order]))


def clip_blueprint(robot_color: Sequence[int] = (128, 128, 128, 255),
                   kinds: Sequence[str] | None = None) -> rrb.Blueprint:
    """The clips' layout: the 3D scene over the events, the time series in tabs, the report on the right.

    Written once per dataset (:func:`save_clip_blueprint`, ``blueprint.rbl``), not into each recording: it
    cost ~64 kB a file (each view is two entities, each container one, with their fields in the chunk
    index). Three tabs, one plot entity each, group the series: the angles of the joints near a limit vs
    their limits; velocities and limit ratios (the max ratios over all joints, per-joint velocities and torque
    ratios of the joints near a limit); contacts, floor distance, root/CoM height and keypoint error.

    Args:
        robot_color: RGBA 0-255 of the robot's geoms (:func:`robot_rgba`): the 3D view's default colour.
        kinds: the geometry archetypes the robot uses (:func:`robot_geom_kinds`; None = all): only those get
            the view's defaults.
    """
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin=f"/{WORLD}", name="Robot, human, contacts (Z up)",
                                  defaults=robot_style_defaults(robot_color, kinds)),
                rrb.TextLogView(origin=f"/{REPORT}/events", name="Verdict and checks"),
                row_shares=[3, 1]),
            rrb.Tabs(
                rrb.TimeSeriesView(origin=f"/{PLOTS}/joint_pos", name="Joint angles near a limit"),
                rrb.TimeSeriesView(origin=f"/{PLOTS}/limits", name="Velocities and limit ratios"),
                rrb.TimeSeriesView(origin=f"/{PLOTS}/ground", name="Contacts, floor, root, keypoints")),
            rrb.TextDocumentView(origin=f"/{REPORT}/summary", name="Report"),
            column_shares=[3, 2, 1.3]),
        collapse_panels=False,
    )


def clip_blueprint_for(model: mujoco.MjModel | None) -> rrb.Blueprint:
    """:func:`clip_blueprint` for a robot: its colour and geometry kinds (None: neutral grey, every kind)."""
    if model is None:
        return clip_blueprint()
    return clip_blueprint(robot_color=robot_rgba(model), kinds=robot_geom_kinds(model))


def save_clip_blueprint(path_rbl: str | os.PathLike[str], model: mujoco.MjModel | None = None, *,
                        app_id: str = APP_ID) -> Path:
    """Write the clips' layout (:func:`clip_blueprint_for` ``model``) as a Rerun blueprint file, atomically.

    The viewer applies it to every recording of the same application id: ``rerun CLIP.rrd blueprint.rbl``
    (or open / drag the ``.rbl`` into a viewer showing clips).

    Returns:
        The written path.
    """
    path = Path(path_rbl)
    with atomic_path(path) as tmp:
        clip_blueprint_for(model).save(app_id, tmp)
    return path


def has_blueprint(path: str | os.PathLike[str]) -> bool:
    """Whether a Rerun file holds a blueprint (a dataset summary, an ``.rbl``, a clip recorded before the
    layout moved to ``blueprint.rbl``); False for a file rerun cannot read."""
    try:
        return bool(rr.chunk.RrdReader(Path(path)).blueprints())
    except Exception:  # noqa: BLE001 (any unreadable file: no blueprint in it)
        return False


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
            sink = ChunkSink()  # as a clip: the chunks go to the stream in one send_chunks call
            recordings = dict(recordings or {})
            table = rr.TextDocument(summary_markdown(reports, recordings), media_type=rr.MediaType.MARKDOWN)
            sink.log("summary/table", table, static=True)
            counts = [sum(r.verdict == v for r in reports) for v in ("accepted", "rejected", "failed")]
            sink.log("summary/bars/verdicts", rr.BarChart(np.asarray(counts, np.float64)), static=True)
            if reports:
                ranks = np.arange(len(order))
                idx = [rr.TimeColumn(TIMELINE_CLIP, sequence=ranks)]
                sink.send_columns("summary/clips", indexes=idx, columns=rr.TextLog.columns(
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
                    sink.log(f"summary/bars/{name}", rr.BarChart(np.nan_to_num(vals, nan=0.0, posinf=0.0,
                                                                               neginf=0.0)), static=True)
                    _send_series(sink, f"summary/metrics/{name}", idx, np.column_stack((vals, thr)),
                                 [m, f"{m} threshold"], exact=True)
            sink.flush_to(rec)
        finally:
            rec.flush()
            rec.disconnect()
    return path
