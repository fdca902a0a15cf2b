"""The clips' layout once per dataset (issue 20): clip recordings carry no blueprint, ``convert --rerun``
writes ``blueprint.rbl`` beside ``summary.rrd``, and ``gbc-mj view`` opens a recording together with it (or
one it builds); joint-angle plots only for the joints near a limit."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from _datasets import write_sample_dataset
from _rerun_cli import RERUN_CLI, needs_rerun_cli
from test_rerun_log import _chunks, _column, _replay, _report, _robot

from gbc_mj.cli import main, view
from gbc_mj.viz import files as viz_files
from gbc_mj.viz import rerun_log as rl


def _verify(path: Path) -> None:
    out = subprocess.run([RERUN_CLI, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120,
                         check=False)
    text = out.stdout + out.stderr
    assert out.returncode == 0 and "verified without error" in text, text


def _stores(path: Path) -> tuple[list[str], list[str]]:
    """(application ids of the recordings, of the blueprints) in a Rerun file."""
    reader = rr.chunk.RrdReader(path)
    return [s.application_id for s in reader.recordings()], [s.application_id for s in reader.blueprints()]


def _clip(path: Path, **kwargs: object) -> Path:
    robot = _robot()
    motion, replay = _replay(robot)
    return rl.record_clip(path, robot, motion, replay, _report(), **kwargs)


@needs_rerun_cli
def test_clip_has_no_blueprint_and_the_rbl_pairs_with_it(tmp_path: Path) -> None:
    clip = _clip(tmp_path / "clip.rrd")
    assert _stores(clip) == ([rl.APP_ID], [])
    assert not rl.has_blueprint(clip)
    rbl = rl.save_clip_blueprint(tmp_path / rl.BLUEPRINT_FILE, _robot().model)
    _verify(rbl)
    assert _stores(rbl) == ([], [rl.APP_ID])  # the viewer pairs a blueprint and recordings by application id
    assert rl.has_blueprint(rbl) and not list(tmp_path.glob(".*.tmp"))
    embedded = _clip(tmp_path / "old.rrd", embed_blueprint=True)  # the layout before: ~64 kB in every file
    assert _stores(embedded) == ([rl.APP_ID], [rl.APP_ID])
    assert embedded.stat().st_size > clip.stat().st_size + 40_000
    assert not rl.has_blueprint(tmp_path / "missing.rrd")


def test_find_blueprint_beside_or_in_the_dataset_root(tmp_path: Path) -> None:
    root = tmp_path / "out"
    clip = root / "ACCAD" / "s1" / "walk.rrd"
    clip.parent.mkdir(parents=True)
    clip.write_bytes(b"")
    (tmp_path / viz_files.BLUEPRINT_FILE).write_bytes(b"")  # above the dataset: never used
    assert viz_files.find_blueprint(clip) is None  # no dataset root: only beside the file counts
    (root / "manifest.json").write_text("{}")
    assert viz_files.find_blueprint(clip) is None  # the root has none: stop there
    (root / viz_files.BLUEPRINT_FILE).write_bytes(b"")
    assert viz_files.find_blueprint(clip) == (root / viz_files.BLUEPRINT_FILE).resolve()
    (clip.parent / viz_files.BLUEPRINT_FILE).write_bytes(b"")
    assert viz_files.find_blueprint(clip) == (clip.parent / viz_files.BLUEPRINT_FILE).resolve()


@needs_rerun_cli
def test_view_opens_a_recording_with_its_dataset_blueprint(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    spawned: list[tuple[Path, Path | None]] = []
    monkeypatch.setattr(view, "spawn_viewer",
                        lambda path, blueprint=None: spawned.append((path, blueprint)) or 1)
    monkeypatch.setenv("DISPLAY", ":99")
    root = tmp_path / "out"
    clip = _clip(root / "sub" / "clip.rrd")
    rl.record_dataset_summary(root / "summary.rrd", [_report()],
                              recordings={"tiny/tiny_walk": "sub/clip.rrd"})
    rbl = rl.save_clip_blueprint(root / rl.BLUEPRINT_FILE, _robot().model)
    assert main(["view", str(clip), "--json"]) == 0
    assert spawned[-1] == (clip, rbl.resolve())
    assert json.loads(capsys.readouterr().out)["blueprint"] == str(rbl.resolve())
    assert main(["view", str(root / "summary.rrd")]) == 0  # the summary keeps its own layout
    assert spawned[-1] == (root / "summary.rrd", None)
    rbl.unlink()  # no dataset blueprint: one is built (the report beside names no registered robot)
    assert main(["view", str(clip)]) == 0
    built = spawned[-1][1]
    assert built is not None and built.name == rl.BLUEPRINT_FILE and built.parent != root
    _verify(built)


@needs_rerun_cli
def test_view_save_leaves_the_blueprint_beside_the_copy(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(view, "spawn_viewer", lambda *a: pytest.fail("--save must never open a viewer"))
    root = tmp_path / "out"
    clip = _clip(root / "clip.rrd")
    (root / "manifest.json").write_text("{}")
    rbl = rl.save_clip_blueprint(root / rl.BLUEPRINT_FILE, _robot().model)
    dest = tmp_path / "elsewhere" / "copy.rrd"
    assert main(["view", str(clip), "--save", str(dest)]) == 0
    assert dest.read_bytes() == clip.read_bytes()
    assert (dest.parent / rl.BLUEPRINT_FILE).read_bytes() == rbl.read_bytes()  # the dataset's, copied
    lone = tmp_path / "lone" / "clip.rrd"
    _clip(lone)
    assert main(["view", str(lone), "--save", str(tmp_path / "lone2" / "c.rrd")]) == 0
    _verify(tmp_path / "lone2" / rl.BLUEPRINT_FILE)  # none anywhere: built beside the copy


@needs_rerun_cli
def test_convert_writes_one_blueprint_per_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = write_sample_dataset(tmp_path / "in", ("stand", "squat"), lambda k: f"s{k}")
    out = tmp_path / "out"
    assert main(["convert", "--input", str(data), "--out", str(out), "--workers", "1", "--no-progress",
                 "--rerun"]) == 0
    rbl = out / rl.BLUEPRINT_FILE
    _verify(rbl)
    assert _stores(rbl) == ([], [rl.APP_ID])
    clips = sorted(out.rglob("*.rrd"))
    assert [p.name for p in clips if p.parent == out] == ["summary.rrd"] and len(clips) == 3
    for clip in clips:
        _verify(clip)
        apps, blueprints = _stores(clip)
        if clip.name == "summary.rrd":
            assert blueprints == apps  # its own layout, under its own application id
        else:
            assert apps == [rl.APP_ID] and blueprints == []
            assert viz_files.find_blueprint(clip) == rbl.resolve()
    capsys.readouterr()
    clip = next(p for p in clips if p.name != "summary.rrd")
    assert main(["view", str(clip), "--save", str(tmp_path / "v" / clip.name), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["blueprint"] == str(tmp_path / "v" / rl.BLUEPRINT_FILE)
    assert (tmp_path / "v" / rl.BLUEPRINT_FILE).read_bytes() == rbl.read_bytes()


def test_joints_near_limit_rule() -> None:
    lim = np.array([[-1.0, 1.0], [0.0, 2.0], [-np.inf, np.inf], [0.0, 1.0]])
    q = np.zeros((5, 4))
    q[:, 0] = np.linspace(-0.5, 0.5, 5)  # 0.5 from either limit: far
    q[:, 1] = [1.0, 1.5, 1.8, 1.6, 1.0]  # 0.2 = 10 % of the range from the upper limit: near
    q[:, 3] = [0.5, 0.5, 0.5, 0.5, -0.01]  # beyond the lower limit at one frame: near
    assert rl.joints_near_limit(q, lim).tolist() == [1, 2, 3]  # 2: no finite range, always shown
    q[2, 1] = 1.79  # 0.21 from it: not within 10 %
    assert rl.joints_near_limit(q, lim).tolist() == [2, 3]
    assert rl.joints_near_limit(q, lim, fraction=0.11).tolist() == [1, 2, 3]
    assert rl.joints_near_limit(np.zeros((0, 4)), lim).tolist() == [2]


def test_joint_angle_plots_only_near_a_limit(tmp_path: Path) -> None:
    """The tiny clip's left knee comes near its upper limit, the other joints do not: one angle plot and its
    two limit lines; every joint still in the max position ratio; ``all_joint_plots`` gives the old four."""
    robot = _robot()
    motion, _ = _replay(robot)
    chunks = _chunks(_clip(tmp_path / "c.rrd"))
    assert _column(chunks["/plots/joint_pos/q"], "SeriesLines:names")[0] == ["left_knee [rad]"]
    limit_names = _column(chunks["/plots/joint_pos/limits"], "SeriesLines:names")[0]
    assert limit_names == ["left_knee lo", "left_knee hi"]
    assert _column(chunks["/plots/joint_pos/limits"], "Scalars:scalars")[0] == pytest.approx([0.0, 1.2])
    limits = _column(chunks["/plots/limits/series"], "SeriesLines:names")[0]
    ratio = np.array([r[limits.index("max |q - mid| / half range")]
                      for r in _column(chunks["/plots/limits/series"], "Scalars:scalars")])
    lo, hi = robot.joint_limits.T
    want = (np.abs(motion.joint_pos - (lo + hi) / 2) / ((hi - lo) / 2)).max(axis=1)
    np.testing.assert_allclose(ratio, want, rtol=1e-6)
    every = _chunks(_clip(tmp_path / "all.rrd", all_joint_plots=True))
    assert len(_column(every["/plots/joint_pos/q"], "SeriesLines:names")[0]) == 4
