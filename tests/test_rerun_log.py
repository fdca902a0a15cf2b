"""Rerun recordings: written headless to tmp_path, checked with the ``rerun rrd`` CLI (verify, entities)."""

from __future__ import annotations

import argparse
import re
import subprocess
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from _rerun_cli import RERUN_CLI, needs_rerun_cli
from _robot_stub import RobotStub
from scipy.spatial.transform import Rotation

from gbc_mj.cli import view
from gbc_mj.errors import ConfigError
from gbc_mj.export.gbc import save_gbc
from gbc_mj.sim.dynamics import inverse_dynamics
from gbc_mj.sim.replay import ReplayConfig
from gbc_mj.sim.replay import replay as replay_motion
from gbc_mj.sim.wrench import contact_wrench
from gbc_mj.transforms import quat_mul
from gbc_mj.types import CheckResult, ClipReport, ReplayResult, RobotMotion
from gbc_mj.viz import rerun_log as rl
from gbc_mj.viz import rerun_robot as rr_robot
from gbc_mj.viz.overlay import replay_torques

# A tiny robot with one geom of every drawable primitive type plus an inline mesh, two feet and a floor.
MJCF = """
<mujoco model="tiny">
  <asset><mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <body name="pelvis" pos="0 0 0.6">
      <freejoint name="root"/>
      <geom name="torso" type="box" size="0.1 0.08 0.12" pos="0 0 0.1" quat="0.9659 0 0 0.2588"/>
      <geom name="head" type="sphere" size="0.06" pos="0 0 0.3"/>
      <geom name="belt" type="ellipsoid" size="0.12 0.1 0.04"/>
      <geom name="hat" type="mesh" mesh="tet" pos="0 0 0.38"/>
      <body name="imu" pos="0 0 0.2"><site name="imu_site"/></body>
      <body name="left leg" pos="0 0.06 -0.05">
        <joint name="left_hip" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
        <geom name="left_thigh" type="capsule" size="0.03 0.2" pos="0 0 -0.2"/>
        <body name="left_foot" pos="0 0 -0.45">
          <joint name="left_knee" type="hinge" axis="0 1 0" range="0 2.5"/>
          <geom name="left_sole" type="box" size="0.08 0.03 0.01"/>
          <site name="left_foot_site" pos="0 0 -0.01"/>
        </body>
      </body>
      <body name="right_leg" pos="0 -0.06 -0.05">
        <joint name="right_hip" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
        <geom name="right_thigh" type="cylinder" size="0.03 0.2" pos="0 0 -0.2"/>
        <body name="right_foot" pos="0 0 -0.45">
          <joint name="right_knee" type="hinge" axis="0 1 0" range="0 2.5"/>
          <geom name="right_sole" type="box" size="0.08 0.03 0.01"/>
          <site name="right_foot_site" pos="0 0 -0.01"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
DOFS = ("left_hip", "left_knee", "right_hip", "right_knee")
FEET = ("left_foot", "right_foot")
T = 40
DT = 0.02


def _robot() -> SimpleNamespace:
    """The CompiledRobot attributes the recorder reads, on the inline model."""
    model = mujoco.MjModel.from_xml_string(MJCF)
    ns = RobotStub(
        name="tiny", model=model, dof_names=DOFS,
        # the left knee (0.8 +- 0.3 rad) comes within 0.1 rad, under 10 % of its range, of its upper limit:
        # the one joint-angle plot; the other joints stay > 0.3 of their range away
        joint_limits=np.array([[-1.5, 1.5], [0.0, 1.2], [-1.5, 1.5], [0.0, 2.5]]),
        velocity_limits=np.array([10.0, 10.0, np.nan, 10.0]),
        effort_limits=np.array([50.0, 50.0, 50.0, 0.0]),
        foot_names=FEET, root_body_id=1, standing_root_height_m=0.6,
    )
    return ns


def _replay(robot: SimpleNamespace) -> tuple[RobotMotion, ReplayResult]:
    """A swinging-legs clip replayed with mj_kinematics, plus contact points with a penetration at frame 5."""
    m = robot.model
    d = mujoco.MjData(m)
    t = np.arange(T) * DT
    q = np.column_stack((0.5 * np.sin(2 * np.pi * t), 0.8 + 0.3 * np.sin(2 * np.pi * t),
                         -0.5 * np.sin(2 * np.pi * t), 0.8 - 0.3 * np.sin(2 * np.pi * t)))
    root = np.column_stack((0.5 * t, np.zeros(T), np.full(T, 0.6)))
    yaw = 0.2 * t
    quat = np.column_stack((np.cos(yaw / 2), np.zeros(T), np.zeros(T), np.sin(yaw / 2)))
    qpos = np.concatenate((root, quat, q), axis=1)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_site") for f in FEET]
    xpos, xquat, foot = [], [], []
    for k in range(T):
        d.qpos[:] = qpos[k]
        mujoco.mj_kinematics(m, d)
        xpos.append(d.xpos.copy())
        xquat.append(d.xquat.copy())
        foot.append(d.site_xpos[sites].copy())
    foot_pos = np.asarray(foot)
    floor_dist = foot_pos[:, :, 2] - 0.0
    contact_sim = floor_dist < 0.05
    c_frame = np.array([0, 0, 5, 5, 5, 30], np.int64)
    c_pos = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0.1, -0.01], [0.2, -0.1, 0.0], [0.3, 0, -0.02],
                      [1, 0, 0]])
    c_dist = np.array([0.001, 0.002, -0.01, 0.0005, -0.02, 0.003])
    c_foot = np.array([0, 1, 0, 1, -1, 0], np.int64)
    sc = np.zeros(T)
    sc[10] = 0.004
    pair = np.full((T, 2), -1, np.int64)
    pair[10] = (3, 5)
    replay = ReplayResult(
        qpos=qpos, body_pos_w=np.asarray(xpos), body_quat_w=np.asarray(xquat), foot_pos_w=foot_pos,
        foot_floor_dist=floor_dist, foot_contact_sim=contact_sim, min_floor_dist=floor_dist.min(axis=1),
        self_collision_depth=sc, com_pos_w=np.asarray(xpos)[:, 1], contact_frame=c_frame, contact_pos_w=c_pos,
        contact_dist=c_dist, contact_foot=c_foot, root_z_offset_m=0.0, dt=DT, self_collision_pair=pair)
    motion = RobotMotion(
        robot="tiny", dof_names=DOFS, dt=DT, joint_pos=q, joint_pos_raw=q, root_pos_w=root, root_quat_w=quat,
        human_pose_aa=np.zeros((T, 66)), foot_names=FEET, foot_contact=floor_dist < 0.04,
        foot_contact_sim=contact_sim, title="tiny_walk", keypoint_error_m=np.full((T, 3), 0.02))
    return motion, replay


def _report(passed: bool = False) -> ClipReport:
    checks = {
        "penetration": CheckResult("penetration", 0.02, 0.01, passed, 5, "m"),
        "joint_limits": CheckResult("joint_limits", 0.0, 0.0, True, None, "rad"),
        "flight": CheckResult("flight", 0.1, 0.3, True, 12, "s"),
    }
    return ClipReport(clip="tiny/tiny_walk", verdict="accepted" if passed else "rejected",
                      reasons=() if passed else ("penetration 0.02 m > 0.01 m at frame 5",), frames=T,
                      fps=1 / DT, robot="tiny", checks=checks, keypoint_error_cm={"mean": 2.0, "median": 2.0,
                                                                                   "p95": 2.0, "max": 2.0})


def _verify(path: Path) -> None:
    out = subprocess.run([RERUN_CLI, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "verified without error" in out.stdout + out.stderr


def _entities(path: Path) -> dict[str, str]:
    """Entity path -> the data columns printed by ``rerun rrd print`` (one line per chunk)."""
    out = subprocess.run([RERUN_CLI, "rrd", "print", str(path)], capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 0, out.stderr
    found: dict[str, str] = {}
    for m in re.finditer(r"^Chunk\(.*?\) with (\d+) rows .*? - (/\S*) - data columns: \[(.*)\]$",
                         out.stdout + out.stderr, re.M):
        found[m.group(2)] = found.get(m.group(2), "") + " " + m.group(3) + f" rows={m.group(1)}"
    return found


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SimpleNamespace]:
    robot = _robot()
    motion, replay = _replay(robot)
    raw = np.random.default_rng(0).normal(size=(T, 22, 3)) * 0.3
    human = rl.align_human_to_robot(raw, replay.body_pos_w[:, 1], standing_root_height_m=0.6)
    torques = np.tile([30.0, -20.0, 5.0, 1.0], (T, 1))  # joint 0 at 0.6 of its limit, the others below 0.5
    path = tmp_path_factory.mktemp("rrd") / "sub" / "clip.rrd"
    out = rl.record_clip(path, robot, motion, replay, _report(), human_pos_w=human, torques=torques)
    assert out == path
    return path, robot


@needs_rerun_cli
def test_clip_recording_verifies(clip: tuple[Path, SimpleNamespace]) -> None:
    path, _ = clip
    assert path.stat().st_size > 0
    assert not list(path.parent.glob(".*.tmp"))  # the atomic temp file is gone
    _verify(path)


@needs_rerun_cli
def test_clip_recording_entities(clip: tuple[Path, SimpleNamespace]) -> None:
    path, robot = clip
    ents = _entities(path)
    left, right = "/world/robot/pelvis/left_leg", "/world/robot/pelvis/right_leg"  # one entity per body
    expected_geoms = {  # each body's geoms on the body's own entity, one archetype per kind
        "/world/robot/pelvis": ("Boxes3D", "Ellipsoids3D", "Mesh3D"), left: ("Capsules3D",),
        right: ("Cylinders3D",), f"{left}/left_foot": ("Boxes3D",), "/world/floor": ("Boxes3D",),
    }
    for ent, archs in expected_geoms.items():
        assert ent in ents and all(a in ents[ent] for a in archs), (ent, sorted(ents))
    assert not any(e.startswith("/world/robot") and e.rsplit("/", 1)[-1] in ("torso", "head", "hat", "q")
                   for e in ents)
    root = ents["/world/robot/pelvis"]  # the free root: translation + quaternion every frame
    assert "Transform3D:translation" in root and "Transform3D:quaternion" in root and f"rows={T}" in root
    for hinge in (left, right, f"{left}/left_foot", f"{right}/right_foot"):  # fixed frame + angle per row
        assert "Transform3D:rotation_axis_angle" in ents[hinge] and "Transform3D:translation" in ents[hinge]
        assert 0.5 * T < int(re.findall(r"rows=(\d+)", ents[hinge])[0]) <= T
    for ent in [e for e in ents if e.startswith("/world/robot")]:  # geometry rides in the transform chunk
        assert ents[ent].count("rows=") == 1, ent
    assert not any("imu" in e for e in ents)  # a body without geometry needs no transform
    assert "/world" in ents and "ViewCoordinates" in ents["/world"]
    assert "AnnotationContext" in ents["/world/human"] and "/world/human/bones" not in ents
    for ent in ("/world/human/joints", "/world/contacts/feet", "/world/contacts/floor_points",
                "/world/penetration/floor", "/world/penetration/self", "/report/summary", "/report/events",
                "/plots/ground", "/plots/limits/series", "/plots/limits/one"):
        assert ent in ents, (ent, sorted(ents))
    for gone in ("/world/contacts/sim", "/world/contacts/kinematic", "/plots/root", "/plots/floor",
                 "/plots/torque_ratio/joints", "/plots/joint_vel/qd"):  # merged into the entities above
        assert gone not in ents
    assert f"rows={T}" in ents["/plots/joint_pos/q"] and "rows=2" in ents["/plots/joint_pos/limits"]
    assert "Scalars:scalars" in ents["/plots/joint_pos/q"]
    # sparse: rows at frame 0, at the penetrating contacts' frame 5 and the frame after it
    assert "rows=3" in ents["/world/penetration/floor"]
    assert "rows=3" in ents["/world/contacts/floor_points"]  # the one non-foot contact (frame 5)
    assert ents["/world/contacts/floor_points"].count("rows=") == 1  # its style in row 0, no static chunk
    assert "TextLog" in ents["/report/events"] and "TextDocument" in ents["/report/summary"]
    # no blueprint in the recording: the layout is the dataset's blueprint.rbl
    assert not any(e.startswith(("/viewport", "/container", "/view")) for e in ents)
    reader = rr.chunk.RrdReader(path)
    assert reader.blueprints() == [] and len(reader.recordings()) == 1
    assert not rl.has_blueprint(path)


def _chunks(path: Path) -> dict[str, list[object]]:
    """Entity path -> the recording's chunks at that entity (read back with rerun's own reader)."""
    reader = rr.chunk.RrdReader(path)
    out: dict[str, list[object]] = {}
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def _column(chunks: list[object], name: str) -> list[object]:
    """The rows of component ``name`` over ``chunks`` (None where a row holds none)."""
    rows: list[object] = []
    for c in chunks:
        rb = c.to_record_batch()  # type: ignore[attr-defined]
        if name in rb.schema.names:
            rows += rb.column(name).to_pylist()
    return rows


def test_merged_plot_entities_name_every_series(clip: tuple[Path, SimpleNamespace]) -> None:
    """One multi-series entity per view: every series keeps its name and gets a colour."""
    path, robot = clip
    chunks = _chunks(path)
    ground = _column(chunks["/plots/ground"], "SeriesLines:names")[0]
    assert ground[:4] == ["left_foot sim", "left_foot kinematic (x0.9)", "right_foot sim",
                          "right_foot kinematic (x0.9)"]
    assert {"min floor distance [m]", "root z [m]", "mean keypoint error [cm]"} <= set(ground)
    limits = _column(chunks["/plots/limits/series"], "SeriesLines:names")[0]
    assert limits[:3] == ["max |q - mid| / half range", "max |qd| / velocity limit",
                          "max |tau| / effort limit"]
    assert "left_hip |tau| / limit" in limits  # joint 0 reaches 0.6 of its effort limit
    assert "right_hip [rad/s]" in limits  # no velocity limit: always shown
    for ent, names in (("/plots/ground", ground), ("/plots/limits/series", limits)):
        assert len(_column(chunks[ent], "SeriesLines:colors")[0]) == len(names)
        values = [r for r in _column(chunks[ent], "Scalars:scalars") if r is not None]
        assert len(values) == T and all(len(r) == len(names) for r in values)


def test_foot_markers_colours_only_where_a_state_flips(clip: tuple[Path, SimpleNamespace]) -> None:
    """Sim markers at the foot sites, kinematic ones under them on the floor; latest-at of the sparse colour
    rows gives every frame's contact colours."""
    path, robot = clip
    motion, replay = _replay(robot)
    (feet,) = _chunks(path)["/world/contacts/feet"]
    pos = np.array(_column([feet], "Points3D:positions"), dtype=np.float64)
    assert pos.shape == (T, 4, 3)
    np.testing.assert_allclose(pos[:, :2], replay.foot_pos_w, atol=1e-6)
    np.testing.assert_allclose(pos[:, 2:, :2], replay.foot_pos_w[:, :, :2], atol=1e-6)
    assert np.all(pos[:, 2:, 2] == 0.0)
    colors = _column([feet], "Points3D:colors")
    kept = [k for k, c in enumerate(colors) if c is not None]
    assert kept[0] == 0 and len(kept) < T  # states hold for stretches
    held = [colors[kept[np.searchsorted(kept, k, side="right") - 1]] for k in range(T)]

    def packed(mask: np.ndarray, on: tuple[int, ...], off: tuple[int, ...]) -> list[int]:
        return [int.from_bytes(bytes(on if m else off), "big") for m in mask]

    for k in range(T):
        assert held[k] == (packed(replay.foot_contact_sim[k], rl._GREEN, rl._GREY)
                           + packed(motion.foot_contact[k], rl._BLUE, rl._BLUE_FAINT))
    radii = _column([feet], "Points3D:radii")
    assert radii[0] is not None and len(radii[0]) == 4 and all(r is None for r in radii[1:])


@needs_rerun_cli
def test_record_clip_without_optional_parts(tmp_path: Path) -> None:
    robot = _robot()
    motion, replay = _replay(robot)
    motion = motion.replace(foot_contact=None, keypoint_error_m=None)
    replay = ReplayResult(**{**replay.__dict__, "contact_frame": np.zeros(0, np.int64),
                             "contact_pos_w": np.zeros((0, 3)), "contact_dist": np.zeros(0),
                             "contact_foot": np.zeros(0, np.int64), "self_collision_pair": None})
    path = rl.record_clip(tmp_path / "bare.rrd", robot, motion, replay)
    _verify(path)
    ents = _entities(path)
    assert "/world/human/joints" not in ents and "/report/summary" not in ents
    for ent in ("/world/contacts/floor_points", "/world/penetration/floor"):  # no contact at all: no entity
        assert ent not in ents
    chunks = _chunks(path)
    assert len(_column(chunks["/world/contacts/feet"], "Points3D:positions")[0]) == 2  # no kinematic markers
    names = _column(chunks["/plots/limits/series"], "SeriesLines:names")[0]
    assert not any("tau" in n for n in names)  # no torques: no torque ratios
    assert "mean keypoint error [cm]" not in _column(chunks["/plots/ground"], "SeriesLines:names")[0]


@needs_rerun_cli
def test_still_human_is_one_row(tmp_path: Path) -> None:
    robot = _robot()
    motion, replay = _replay(robot)

    def position_rows(human: np.ndarray) -> int:
        path = rl.record_clip(tmp_path / "h.rrd", robot, motion, replay, human_pos_w=human)
        cols = _entities(path)["/world/human/joints"]
        return int(cols.split("Points3D:positions")[1].split("rows=")[1].split()[0])

    still = np.broadcast_to(np.random.default_rng(5).normal(size=(1, 22, 3)), (T, 22, 3)).copy()
    still[:, 3, 2] = 0.5e-4  # the middle of a deadband cell, so the next change stays inside it
    still[T // 2:, 3, 2] += 1e-5  # below the deadband: no new row
    assert position_rows(still) == 1
    still[T // 2:, 3, 2] += 1e-3  # a real move: a second row
    assert position_rows(still) == 2


def test_record_clip_rejects_mismatched_inputs(tmp_path: Path) -> None:
    robot = _robot()
    motion, replay = _replay(robot)
    with pytest.raises(ConfigError, match="human_pos_w has shape"):
        rl.record_clip(tmp_path / "x.rrd", robot, motion, replay, human_pos_w=np.zeros((T, 21, 3)))
    with pytest.raises(ConfigError, match="torques has shape"):
        rl.record_clip(tmp_path / "x.rrd", robot, motion, replay, torques=np.zeros((T, 3)))
    short = motion.replace(joint_pos=motion.joint_pos[:-1], joint_pos_raw=motion.joint_pos_raw[:-1],
                           root_pos_w=motion.root_pos_w[:-1], root_quat_w=motion.root_quat_w[:-1],
                           human_pose_aa=motion.human_pose_aa[:-1], foot_contact=None, foot_contact_sim=None,
                           keypoint_error_m=None)
    with pytest.raises(ConfigError, match="frames"):
        rl.record_clip(tmp_path / "x.rrd", robot, short, replay)
    assert not (tmp_path / "x.rrd").exists()


def test_quaternion_order() -> None:
    q = np.array([[1.0, 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, 0.4]])
    np.testing.assert_array_equal(rl.wxyz_to_xyzw(q), [[0, 0, 0, 1], [0.2, 0.3, 0.4, 0.1]])


def test_sparse_rows() -> None:
    rows, counts = rl.sparse_rows(np.array([2, 2, 3, 7]), 10)
    assert rows.tolist() == [0, 2, 3, 4, 7, 8] and counts.tolist() == [0, 2, 1, 0, 1, 0]
    rows, counts = rl.sparse_rows(np.array([0, 9]), 10)  # no clearing row past the end
    assert rows.tolist() == [0, 1, 9] and counts.tolist() == [1, 0, 1]
    rows, counts = rl.sparse_rows(np.zeros(0, np.int64), 4)
    assert rows.tolist() == [0] and counts.tolist() == [0]


def test_align_human_to_robot() -> None:
    rng = np.random.default_rng(2)
    human = rng.normal(size=(10, 22, 3)) * 0.2
    human[:, 0, 2] = 1.0  # pelvis 1 m above ...
    human[:, 1:, 2] = np.clip(human[:, 1:, 2], 0.0, 0.9)
    human[:, 10, 2] = 0.0  # ... the lowest joint
    root = np.column_stack((np.linspace(0, 1, 10), np.zeros(10), np.full(10, 0.7)))
    out = rl.align_human_to_robot(human, root, standing_root_height_m=0.7)
    np.testing.assert_allclose(out[:, 0] - out[:, 0].mean(0), 0.7 * (human[:, 0] - human[:, 0].mean(0)),
                               atol=1e-12)  # uniform scale 0.7, rigid shift
    np.testing.assert_allclose(np.median(out[:, 0] - root, axis=0), 0.0, atol=1e-12)
    beside = rl.align_human_to_robot(human, root, scale=0.7, offset_w=(0, 1, 0))
    np.testing.assert_allclose(beside - out, np.broadcast_to([0, 1, 0], out.shape), atol=1e-12)
    pinned = rl.align_human_to_robot(human, root, scale=0.7, per_frame=True, yaw_rad=np.pi / 2)
    np.testing.assert_allclose(pinned[:, 0], root, atol=1e-12)
    rel, rel0 = pinned - pinned[:, :1], 0.7 * (human - human[:, :1])
    np.testing.assert_allclose(rel[..., 0], -rel0[..., 1], atol=1e-12)  # +90 deg about Z: x' = -y, y' = x
    np.testing.assert_allclose(rel[..., 1], rel0[..., 0], atol=1e-12)
    np.testing.assert_allclose(rel[..., 2], rel0[..., 2], atol=1e-12)
    with pytest.raises(ConfigError, match="22, 3"):
        rl.align_human_to_robot(human[:, :5], root)


def test_report_markdown_lists_failed_first() -> None:
    md = rl.report_markdown(_report())
    assert "REJECTED" in md and "penetration 0.02 m > 0.01 m" in md
    assert md.index("| penetration |") < md.index("| flight |")


@needs_rerun_cli
def test_dataset_summary(tmp_path: Path) -> None:
    good = _report(passed=True)
    bad = _report(passed=False)
    worse = ClipReport(clip="c/worst", verdict="rejected", reasons=("two checks",), frames=T, fps=50,
                       robot="tiny",
                       checks={**bad.checks, "flight": CheckResult("flight", 0.9, 0.3, False, 3, "s")})
    failed = ClipReport(clip="c/broken", verdict="failed", reasons=("bad file",), frames=0, fps=50,
                        robot="tiny")
    reports = [good, bad, worse, failed]
    assert rl.severity_order(reports) == [3, 2, 1, 0]
    md = rl.summary_markdown(reports)
    rows = [ln for ln in md.splitlines() if ln.startswith("| ") and not ln.startswith("| rank")]
    assert [r.split(" | ")[1] for r in rows] == ["c/broken", "c/worst", "tiny/tiny_walk", "tiny/tiny_walk"]
    md = rl.summary_markdown(reports, {"c/worst": "c/worst.rrd"})
    assert "[c/worst.rrd](c/worst.rrd)" in next(ln for ln in md.splitlines() if "| c/worst |" in ln)
    path = rl.record_dataset_summary(tmp_path / "summary.rrd", reports, recordings={"c/worst": "c/worst.rrd"})
    _verify(path)
    ents = _entities(path)
    for ent in ("/summary/table", "/summary/clips", "/summary/bars/verdicts", "/summary/bars/penetration",
                "/summary/metrics/penetration", "/summary/metrics/flight"):
        assert ent in ents, (ent, sorted(ents))
    assert "rows=4" in ents["/summary/metrics/penetration"]


def test_only_viz_imports_rerun(repo_root: Path) -> None:
    pattern = re.compile(r"^\s*(import\s+rerun\b|from\s+rerun\b)", re.M)
    offenders = [p.relative_to(repo_root).as_posix() for p in sorted((repo_root / "gbc_mj").rglob("*.py"))
                 if pattern.search(p.read_text(encoding="utf-8"))]
    assert offenders == ["gbc_mj/viz/rerun_log.py", "gbc_mj/viz/rerun_robot.py"]


# -- integration: the real robot, replay, GBC io and the view command ----------------------------------------

def _g1_clip(robot, frames: int = 60, amplitude: float = 0.15) -> tuple[object, RobotMotion, ReplayResult]:
    """A sway of ``robot`` (the session's G1), replayed."""
    t = np.arange(frames) * DT
    q = robot.default_joint_pos + amplitude * np.sin(2 * np.pi * t)[:, None]
    q = np.clip(q, robot.joint_limits[:, 0], robot.joint_limits[:, 1])
    root = np.column_stack((0.4 * t, np.zeros(frames), np.full(frames, robot.standing_root_height_m)))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    pose = np.zeros((frames, 66))
    pose[:, 0] = np.pi / 2  # SMPL Y-up body frame standing in the Z-up world
    motion = RobotMotion(robot=robot.name, dof_names=robot.dof_names, dt=DT, joint_pos=q, joint_pos_raw=q,
                         root_pos_w=root, root_quat_w=quat, human_pose_aa=pose, foot_names=robot.foot_names,
                         title="g1_sway")
    rep = replay_motion(robot, motion, ReplayConfig())
    motion = motion.replace(root_pos_w=root + [0.0, 0.0, rep.root_z_offset_m],
                            foot_contact=rep.foot_contact_sim, foot_contact_sim=rep.foot_contact_sim)
    return robot, motion, rep


@needs_rerun_cli
def test_record_clip_real_replay(tmp_path: Path, g1) -> None:
    robot, motion, rep = _g1_clip(g1)
    path = rl.record_clip(tmp_path / "g1.rrd", robot, motion, rep, _report())
    _verify(path)
    ents = _entities(path)
    assert "/world/robot/pelvis" in ents
    near = rl.joints_near_limit(motion.joint_pos, robot.joint_limits)
    assert ("/plots/joint_pos/limits" in ents) == (near.size > 0)
    kinds = ("Boxes3D", "Ellipsoids3D", "Capsules3D", "Cylinders3D", "Mesh3D")
    geoms = [e for e, cols in ents.items() if e.startswith("/world/robot/") and any(k in cols for k in kinds)]
    m = robot.model
    bodies = {int(m.geom_bodyid[g]) for g in range(m.ngeom) if m.geom_bodyid[g] > 0 and m.geom_rgba[g][3] > 0}
    assert len(geoms) == len(bodies)  # every body with a visible geom draws it on its own entity


@needs_rerun_cli
def test_view_command_saves_headless(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, g1) -> None:
    pytest.importorskip("gbc_mj.export.gbc")

    robot, motion, _ = _g1_clip(g1)
    pkl = save_gbc(tmp_path / "g1_sway.pkl", motion, robot)
    monkeypatch.setattr(view, "spawn_viewer", lambda *a: pytest.fail("--save must never open a viewer"))
    parser = argparse.ArgumentParser()
    view.register(parser.add_subparsers())
    out = tmp_path / "out" / "g1_sway.rrd"
    args = parser.parse_args(["view", str(pkl), "--save", str(out)])
    assert args.handler(args) == 0
    _verify(out)
    ents = _entities(out)
    for ent in ("/world/robot/pelvis", "/world/human/joints", "/plots/limits/series",
                "/world/contacts/feet"):
        assert ent in ents, ent
    copy = tmp_path / "copy.rrd"
    args = parser.parse_args(["view", str(out), "--save", str(copy)])
    assert args.handler(args) == 0
    assert copy.read_bytes() == out.read_bytes()
    args = parser.parse_args(["view", str(pkl), "--save", str(tmp_path / "bad.txt")])
    with pytest.raises(ConfigError, match=r"\.rrd"):
        args.handler(args)


def test_heading_offset() -> None:
    # SMPL standing in the Z-up world (Rx(+90 deg)) faces -Y; a robot facing +X is 90 deg to its left
    stand = np.tile([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0], (5, 1))
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (5, 1))
    assert rl.heading_offset(stand, ident) == pytest.approx(np.pi / 2)
    yaw = 0.7
    turned = quat_mul(np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]), ident)
    assert rl.heading_offset(stand, turned) == pytest.approx(np.pi / 2 + yaw)


def _arrow_columns(columns: object) -> dict[str, object]:
    return {str(c.component_descriptor()): c.as_arrow_array() for c in columns}  # type: ignore[attr-defined]


def _logged_transforms(chunks: list[object]) -> tuple[dict[str, tuple], dict[str, tuple]]:
    """entity -> (translation, quaternion xyzw, axis-angle) columns of the Transform3D data in ``chunks``,
    split into static and per-frame (numpy arrays, one row per chunk row; None where absent)."""
    static: dict[str, tuple] = {}
    temporal: dict[str, tuple] = {}
    for chunk in chunks:
        rb = chunk.to_record_batch()  # type: ignore[attr-defined]
        names = rb.schema.names
        cols = []
        for comp in ("Transform3D:translation", "Transform3D:quaternion", "Transform3D:rotation_axis_angle"):
            if comp not in names:
                cols.append(None)
                continue
            rows = rb.column(comp).to_pylist()
            if comp.endswith("axis_angle"):
                cols.append(np.array([[*r[0]["axis"], r[0]["angle"]] for r in rows]))
            else:
                cols.append(np.array([r[0] for r in rows], dtype=np.float64))
        if any(c is not None for c in cols):
            (static if chunk.is_static else temporal)[chunk.entity_path] = tuple(cols)  # type: ignore
    return static, temporal


def _compose(robot: SimpleNamespace, static: dict, temporal: dict, t: int) -> tuple[np.ndarray, np.ndarray]:
    """World pose of every body from what the recording holds: walk each body's entity path from the world,
    composing the static and per-frame transforms met on the way (with scipy, independent of rerun_log)."""
    m = robot.model
    paths = rl.body_frame_paths(m)
    pos = np.zeros((t, m.nbody, 3))
    rot = [Rotation.identity(t)] * m.nbody
    for b in range(1, m.nbody):
        parts = paths[b].split("/")
        p, r = np.zeros((t, 3)), Rotation.identity(t)
        for k in range(2, len(parts) + 1):
            ent = "/" + "/".join(parts[:k])
            for tr, qu, aa in [c for c in (static.get(ent), temporal.get(ent)) if c is not None]:
                step_p = np.zeros((t, 3)) if tr is None else np.resize(tr, (t, 3))  # a static row repeats
                step_r = Rotation.identity(t)
                if aa is not None:
                    step_r = Rotation.from_rotvec(aa[:, :3] * aa[:, 3:])
                if qu is not None:
                    q = Rotation.from_quat(np.resize(qu, (t, 4)))
                    step_r = step_r * q
                p, r = p + r.apply(step_p), r * step_r
        pos[:, b], rot[b] = p, r
    return pos, np.stack([r.as_quat(scalar_first=True) for r in rot], axis=1)


def _held(frames: dict[str, np.ndarray], temporal: dict[str, tuple], t: int) -> dict[str, tuple]:
    """Latest-at: each entity's rows spread over all ``t`` frames (a frame with no row shows the last)."""
    out = {}
    for ent, cols in temporal.items():
        rows = np.searchsorted(frames[ent], np.arange(t), side="right") - 1
        out[ent] = tuple(None if c is None else c[rows] for c in cols)
    return out


def _row_frames(chunks: list[object]) -> dict[str, np.ndarray]:
    return {c.entity_path: np.asarray(c.to_record_batch().column("frame").to_pylist())  # type: ignore
            for c in chunks if not c.is_static}  # type: ignore[attr-defined]


_FLOAT32_TOL = 2e-5  # [m], [1]: the float32 transforms composed over the tree, every frame written


def deadband_bound(model: mujoco.MjModel, deadband: float) -> tuple[np.ndarray, np.ndarray]:
    """Per body, how far the held (latest-at) pose can be from the exact one when each transform is written
    only where it left its ``deadband`` cell (rr_robot.changed_rows: every held value is within ``deadband``
    of the exact one, per component): (nbody,) position bound [m] and (nbody,) rotation-angle bound [rad].

    Per jointed ancestor-or-self ``a`` of the body, its error turns everything below it: a split hinge by
    < deadband [rad]; another jointed body (the free root) by 4 asin(deadband) (unit quaternions whose
    components differ by < deadband are < 2 deadband apart, and |q - q'| = 2 sin(angle / 4)), and it shifts
    by < sqrt(3) deadband [m]. A rotation by e about a point r away moves it by 2 r sin(e / 2) <= e r, where r
    is bounded by the summed body offsets from ``a`` down to the body (joints sit at body origins). Angles add
    along the chain (the rotation metric is bi-invariant); positions add to first order (the second-order
    terms, ~deadband^2 x 1 m, are below the float32 slack)."""
    nb = model.nbody
    pos_bound, ang_bound = np.zeros(nb), np.zeros(nb)
    offset = np.linalg.norm(np.asarray(model.body_pos, dtype=np.float64), axis=1)
    for b in range(1, nb):
        a, reach = b, 0.0  # reach: bound on the distance from a's origin to b's origin [m]
        while a > 0:
            if int(model.body_jntnum[a]) > 0:
                if rr_robot.is_split_hinge(model, a):
                    ang, shift = deadband, 0.0
                else:
                    ang, shift = 4.0 * np.arcsin(min(deadband, 1.0)), np.sqrt(3.0) * deadband
                ang_bound[b] += ang
                pos_bound[b] += shift + ang * reach
            reach += offset[a]
            a = int(model.body_parentid[a])
    return pos_bound, ang_bound


def test_deadband_bound_of_the_g1(g1) -> None:
    """The bound at the recording's deadband, as the rerun_robot.POSE_DEADBAND comment quotes it."""
    robot, _, _ = _g1_clip(g1, 2)
    m = robot.model
    pos, ang = deadband_bound(m, rr_robot.POSE_DEADBAND)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(m.nbody)]
    hand = [b for b, name in enumerate(names) if "wrist_yaw" in name]
    assert hand and pos.max() == pytest.approx(pos[hand].max())  # the hands are the worst off
    assert 5e-3 < pos.max() < 1e-2 and ang.max() < 1.5e-2  # 8 mm, 0.8 deg at 1e-3 rad
    assert deadband_bound(m, 1e-4)[0].max() == pytest.approx(0.1 * pos.max(), rel=1e-3)


_DB = rr_robot.POSE_DEADBAND
_COMPOSE_CASES = [("tiny", 0.0), ("g1", 0.0), ("tiny", _DB), ("g1", _DB), ("g1_slow", _DB), ("g1_slow", 1e-4)]


@pytest.mark.parametrize("which, deadband", _COMPOSE_CASES)
def test_logged_transforms_compose_to_the_replay_poses(which: str, deadband: float, g1) -> None:
    """The nested, parent-relative transforms of the recording give back every drawn body's world pose:
    to float32 round-off with every frame written; with still joints skipping rows, within the deadband's
    bound (:func:`deadband_bound`, per body) plus that round-off."""
    if which == "tiny":
        robot = _robot()
        _, replay = _replay(robot)
    else:  # g1_slow: every joint moves < 1e-3 rad a frame, so rows skip and held values lag
        robot, _, replay = _g1_clip(g1, 30) if which == "g1" else _g1_clip(g1, 50, amplitude=0.005)
    m = robot.model
    geometry = rl.robot_geometry(robot)
    drawn = geometry.drawn
    assert geometry.animated == rl.animated_bodies(m, drawn)
    sink = rl.ChunkSink()
    rr_robot.log_body_transforms(sink, m, replay, geometry=geometry, deadband=deadband)
    t = replay.num_frames
    static, temporal = _logged_transforms(list(geometry.chunks) + sink.chunks)
    frames = _row_frames(sink.chunks)
    if deadband == 0:
        assert all(len(f) == t for f in frames.values())
    else:
        assert sum(len(f) for f in frames.values()) < t * len(frames)  # still stretches skipped
    pos, quat = _compose(robot, static, _held(frames, temporal, t), t)
    pos_bound, ang_bound = deadband_bound(m, deadband)
    pos_err = np.linalg.norm(pos[:, drawn] - replay.body_pos_w[:, drawn], axis=-1)  # (T, drawn) [m]
    assert np.all(pos_err <= pos_bound[drawn] + _FLOAT32_TOL), (pos_err.max(), pos_bound[drawn].max())
    got, want = quat[:, drawn], replay.body_quat_w[:, drawn]
    ang_err = 2.0 * np.arccos(np.clip(np.abs((got * want).sum(axis=-1)), 0.0, 1.0))  # rotation angle [rad]
    # arccos near 1 amplifies float32 round-off: sqrt(2 x 1e-7)-sized angles are noise, not error
    assert np.all(ang_err <= ang_bound[drawn] + 1e-3 * (deadband == 0) + _FLOAT32_TOL), ang_err.max()
    quat_err = np.minimum(np.abs(got - want).max(axis=-1), np.abs(got + want).max(axis=-1))
    if deadband == 0:
        assert quat_err.max() < _FLOAT32_TOL
    if which == "g1_slow":  # the bound is not vacuous: the lag shows (0.9 mm, 4 mrad at 1e-3), below it
        assert pos_err.max() > 0.05 * pos_bound[drawn].max() and ang_err.max() > 0.1 * ang_bound[drawn].max()
    hinge_rows = [e for e, c in temporal.items() if c[2] is not None]
    assert len(hinge_rows) >= (4 if which == "tiny" else 29)  # the joints travel as one angle per row
    for e, (tr, _, aa) in temporal.items():  # per row only the angle varies: the fixed frame and axis repeat
        if aa is not None:
            assert tr is not None and np.all(tr == tr[0]) and np.all(aa[:, :3] == aa[0, :3]), e


def test_changed_rows_bound_the_held_value() -> None:
    x = np.cumsum(np.random.default_rng(4).normal(scale=3e-5, size=(500, 2)), axis=0)
    keep = rl.changed_rows(x, 1e-4)
    assert keep[0] and 0 < keep.sum() < 500
    held = x[np.flatnonzero(keep)[np.cumsum(keep) - 1]]  # latest-at of the kept rows
    assert np.abs(held - x).max() < 1e-4
    assert rl.changed_rows(x, 0.0).all()


def test_body_geometry_places_each_geom_in_the_body_frame() -> None:
    """Instances carry their geom's pose (capsules from their end cap); a mesh has the pose baked in."""
    robot = _robot()
    m = robot.model
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 1 and m.geom_rgba[g][3] > 0]
    archs = {type(a).__name__: a for a in rl.body_geometry(m, geoms, rl.robot_rgba(m))}
    assert sorted(archs) == ["Boxes3D", "Ellipsoids3D", "Mesh3D"]
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "torso")
    box = archs["Boxes3D"]
    np.testing.assert_allclose(box.centers.as_arrow_array().to_pylist()[0], m.geom_pos[torso], atol=1e-6)
    np.testing.assert_allclose(box.quaternions.as_arrow_array().to_pylist()[0],
                               rl.wxyz_to_xyzw(m.geom_quat[torso]), atol=1e-6)
    assert box.colors is None and box.fill_mode is None  # the blueprint's defaults (one per view)
    assert len(archs["Ellipsoids3D"].half_sizes.as_arrow_array()) == 2  # head and belt: one batch
    hat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "hat")
    mesh = int(m.geom_dataid[hat])
    local = m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
    want = Rotation.from_quat(m.geom_quat[hat], scalar_first=True).apply(local) + m.geom_pos[hat]
    got = np.array(archs["Mesh3D"].vertex_positions.as_arrow_array().to_pylist())
    np.testing.assert_allclose(got, want, atol=1e-6)
    leg = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "left_thigh")
    cap = rl.body_geometry(m, [leg], rl.robot_rgba(m))[0]
    start = np.array(cap.translations.as_arrow_array().to_pylist()[0])
    length = cap.lengths.as_arrow_array().to_pylist()[0]
    np.testing.assert_allclose(start + [0, 0, length / 2], m.geom_pos[leg], atol=1e-6)  # centred on the geom
    m.geom_rgba[leg] = (1.0, 0.0, 0.0, 1.0)  # off the robot colour: the geom carries its own
    assert rl.body_geometry(m, [leg], (128, 128, 128, 255))[0].colors is not None


def test_geometry_built_once_per_robot() -> None:
    """The drawing is built once per robot, held by the robot (not a module cache); another robot, even one of
    the same description, builds its own, and equals what the uncached builder makes."""
    robot = _robot()
    a = rl.robot_geometry(robot)
    assert rl.robot_geometry(robot) is a and a.paths == rl.body_frame_paths(robot.model)
    other = _robot()
    b = rl.robot_geometry(other)
    assert b is not a and b.paths == a.paths == rl.build_robot_geometry(other.model).paths


def test_replay_torques_are_the_checked_ones(g1) -> None:
    """The plotted torques are the torque check's (the contact-wrench computation on the replay's own
    qfrc_inverse), equal to a fresh mj_inverse pass on copies of the same states."""
    robot, _, rep = _g1_clip(g1, 40)
    assert rep.qfrc_inverse is not None
    tau = replay_torques(robot, rep)
    fresh_rep = replace(rep, qpos=rep.qpos.copy(), qfrc_inverse=None)
    dyn = inverse_dynamics(robot, fresh_rep.qpos, rep.dt, body_pos_w=rep.body_pos_w, body_quat_w=rep.body_quat_w)
    fresh = contact_wrench(robot, fresh_rep, dyn).joint_torque
    assert tau is not None and tau.shape == fresh.shape
    np.testing.assert_allclose(tau, fresh, rtol=1e-6, atol=1e-6 * max(1.0, float(np.abs(fresh).max())))


def test_fast_scalars_match_rerun_conversion() -> None:
    idx = rr_robot.time_index(np.arange(5))
    for values in (np.arange(5.0), np.arange(15.0).reshape(5, 3)):
        sink = rl.ChunkSink()
        rl._send_series(sink, "plots/x", idx, values, ["a", "b", "c"][: 1 if values.ndim == 1 else 3])
        style, data = sink.chunks
        assert style.is_static and not data.is_static and data.num_rows == 5
        slow = rr.chunk.Chunk.from_columns("plots/x", idx, rr.Scalars.columns(scalars=values))
        assert data.to_record_batch().column("Scalars:scalars").equals(
            slow.to_record_batch().column("Scalars:scalars"))


def test_first_row_only_holds_values_in_row_zero() -> None:
    values = pa.array([1.0, 2.0], pa.float32())
    col = rr_robot.first_row_only("Capsules3D:radii", values, 4).as_arrow_array()
    assert col.to_pylist() == [[1.0, 2.0], None, None, None]  # null = no data in that row (latest-at: row 0)
    assert len(rr_robot.first_row_only("Capsules3D:radii", values, 0).as_arrow_array()) == 0


def test_g1_recording_size_budget(tmp_path: Path, g1) -> None:
    """The file-index and chunk costs that set a recording's fixed size stay down: one chunk per robot body,
    no static chunk for a jointed body, and at most ~200 (entity, component) fields (each ~0.7 kB of
    footer on the G1 tree)."""
    robot, motion, rep = _g1_clip(g1)
    path = rl.record_clip(tmp_path / "g1.rrd", robot, motion, rep, _report())
    chunks = _chunks(path)
    robot_ents = [e for e in chunks if e.startswith("/world/robot")]
    assert all(len(chunks[e]) == 1 for e in robot_ents)
    assert not any(c.is_static for e in robot_ents for c in chunks[e])  # type: ignore[attr-defined]
    fields = {(e, n) for e, cs in chunks.items() for c in cs
              for n in c.to_record_batch().schema.names if ":" in n}  # type: ignore[attr-defined]
    assert len(fields) <= 200, len(fields)


def test_clip_series_keep_float32_precision(clip: tuple[Path, SimpleNamespace]) -> None:
    """The plotted values are the exact ones rounded to float32 (what compresses), never worse."""
    path, robot = clip
    motion, _ = _replay(robot)
    rows = np.array(_column(_chunks(path)["/plots/joint_pos/q"], "Scalars:scalars"), dtype=np.float64)
    knee = motion.joint_pos[:, [1]]  # the one joint near a limit
    np.testing.assert_array_equal(rows, knee.astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(rows, knee, rtol=1e-7, atol=1e-12)


def test_rerun_latest_at_fills_row_zero_and_sparse_colours(clip: tuple[Path, SimpleNamespace]) -> None:
    """Rerun's own latest-at (its dataframe engine, the store semantics the viewer queries) reads a body's
    row-0 geometry and the last written foot colours at every frame: a null cell is "no data", not a clear."""
    pytest.importorskip("datafusion")
    path, robot = clip
    motion, replay = _replay(robot)
    reader = rr.chunk.RrdReader(path)
    store = rr.chunk.ChunkStore.from_chunks(reader.stream(store=reader.recordings()[0]).to_chunks())
    frames = np.arange(T)
    leg = "/world/robot/pelvis/left_leg"
    table = store.reader(index="frame", contents=[leg, "/world/contacts/feet"], fill_latest_at=True,
                         using_index_values=frames).to_arrow_table()
    radii = table.column(f"{leg}:Capsules3D:radii").to_pylist()
    assert all(r == pytest.approx([0.03]) for r in radii)
    colors = table.column("/world/contacts/feet:Points3D:colors").to_pylist()
    green = int.from_bytes(bytes(rl._GREEN), "big")
    grey = int.from_bytes(bytes(rl._GREY), "big")
    for k in frames:
        assert colors[k][:2] == [green if c else grey for c in replay.foot_contact_sim[k]]
