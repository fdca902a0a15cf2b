"""`gbc-mj train` and `gbc-mj retarget` end to end on tiny generated clips (contract JSON keys, exit codes)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gbc_mj.cli import main
from gbc_mj.errors import ConfigError
from gbc_mj.load.motion import load_motion
from gbc_mj.retarget.checkpoint import read_checkpoint
from gbc_mj.retarget.train import TrainConfig, train_network
from gbc_mj.samples import DEFAULT_SPECS, write_samples


@pytest.fixture(scope="module")
def clips_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("clips")
    specs = [dataclasses.replace(s, duration_s=1.5) for s in DEFAULT_SPECS if s.name in ("walk", "squat")]
    write_samples(out, fps=30.0, specs=specs)
    return out


def _run(capsys, argv: list[str]) -> tuple[int, dict | None, str]:
    code = main(argv)
    cap = capsys.readouterr()
    doc = json.loads(cap.out) if cap.out.strip() and "--json" in argv else None
    return code, doc, cap.err


@pytest.fixture(scope="module")
def trained(clips_dir, tmp_path_factory):
    ckpt = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    code = main(["train", "--robot", "g1", "--motions", str(clips_dir), "--out", str(ckpt), "--epochs", "1",
                 "--seed", "3", "--no-progress", "--json"])
    assert code == 0
    return ckpt


def test_train_json_keys(clips_dir, tmp_path, capsys) -> None:
    ckpt = tmp_path / "a.pt"
    code, doc, _ = _run(capsys, ["train", "--robot", "g1", "--motions", str(clips_dir / "walk_poses.npz"),
                                 str(clips_dir / "squat_poses.npz"), "--out", str(ckpt), "--epochs", "1",
                                 "--no-progress", "--json"])
    assert code == 0 and ckpt.is_file()
    assert doc["train_clips"] == 1 and doc["val_clips"] == 1  # split by clip
    assert set(doc["val_keypoint_error_cm"]) == {"mean", "median", "p95", "max"}
    assert doc["seconds"] > 0 and all(np.isfinite(v) for v in doc["val_keypoint_error_cm"].values())
    assert ckpt.stat().st_size < 2_000_000


def test_retarget_with_ckpt_and_ik(trained, clips_dir, tmp_path, capsys) -> None:
    src = str(clips_dir / "walk_poses.npz")
    for extra in (["--ckpt", str(trained)], ["--method", "ik"]):
        out = tmp_path / "r.npz"
        code, doc, _ = _run(capsys, ["retarget", "--robot", "g1", *extra, src, "--out", str(out), "--json"])
        assert code == 0
        assert set(doc["keypoint_error_cm"]) == {"mean", "median", "p95", "max"} and doc["frames_per_s"] > 0
        assert doc["limit_violations"] == 0
        z = np.load(out)
        assert z["joint_pos"].shape == (doc["frames"], 29) and list(z["dof_names"])[0].startswith("left_hip")


def test_retarget_polish_steps(trained, clips_dir, tmp_path, capsys) -> None:
    """The default network path takes one Gauss-Newton step; --polish-steps 0 is the bare network, which fits
    the targets worse; a negative count is a usage error."""
    src = str(clips_dir / "walk_poses.npz")
    docs = {}
    for steps in (None, "0"):
        argv = ["retarget", "--robot", "g1", "--ckpt", str(trained), src, "--out", str(tmp_path / "p.npz"), "--json"]
        code, doc, _ = _run(capsys, argv + ([] if steps is None else ["--polish-steps", steps]))
        assert code == 0 and doc["limit_violations"] == 0
        docs[steps] = doc
    assert docs[None]["polish_steps"] == 1 and docs["0"]["polish_steps"] == 0
    assert docs[None]["keypoint_error_cm"]["mean"] < 0.8 * docs["0"]["keypoint_error_cm"]["mean"]
    code, _, err = _run(capsys, ["retarget", "--robot", "g1", "--ckpt", str(trained), src, "--out",
                                 str(tmp_path / "n.npz"), "--polish-steps", "-1"])
    assert code == 2 and "steps" in err and not (tmp_path / "n.npz").exists()


def test_bad_inputs_exit_2(trained, clips_dir, tmp_path, capsys) -> None:
    src = str(clips_dir / "walk_poses.npz")
    code, _, err = _run(capsys, ["retarget", "--robot", "h1", "--ckpt", str(trained), src, "--out",
                                 str(tmp_path / "x.npz")])
    assert code == 2 and "tiny.pt" in err  # a g1 checkpoint for h1
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"garbage")
    code, _, err = _run(capsys, ["retarget", "--robot", "g1", "--ckpt", str(bad), src, "--out",
                                 str(tmp_path / "x.npz")])
    assert code == 2 and "corrupt.pt" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = _run(capsys, ["train", "--robot", "g1", "--motions", str(empty), "--out",
                                 str(tmp_path / "e.pt"), "--epochs", "1", "--no-progress"])
    assert code == 2 and "no motion" in err
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "e.pt").exists()


def test_train_distillation_option(clips_dir, tmp_path, capsys) -> None:
    walk = str(clips_dir / "walk_poses.npz")
    bad, _, err = _run(capsys, ["train", "--robot", "g1", "--motions", walk, "--out", str(tmp_path / "x.pt"),
                                "--distill-weight", "-1", "--no-progress"])
    assert bad == 2 and "--distill-weight" in err and not (tmp_path / "x.pt").exists()
    ckpt = tmp_path / "d.pt"
    code, _, _ = _run(capsys, ["train", "--robot", "g1", "--motions", walk, "--out", str(ckpt), "--epochs", "1",
                               "--distill-weight", "0.5", "--no-progress"])
    assert code == 0 and read_checkpoint(ckpt)["meta"]["train"]["distill_weight"] == 0.5



def test_help_states_default_epochs(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"training epochs (default {TrainConfig().epochs};" in text
    assert "without --epochs, training runs until it is spent" in text


def test_time_budget_alone_decides(clips_dir, g1) -> None:
    """Issue 19 item 13: epochs=None + max_seconds trains until the budget is spent (not the default epochs)
    and the learning-rate cosine spans the budget, ending near min_lr."""
    robot = g1
    clips = [load_motion(clips_dir / f"{n}_poses.npz", target_fps=30.0) for n in ("walk", "squat")]
    budget = 3.0
    cfg = TrainConfig(epochs=None, max_seconds=budget, progress=False, augment_factor=0.0)
    res = train_network(robot, clips, cfg)
    tr = res.meta["train"]
    assert tr["stopped_by"] == "max_seconds" and tr["max_epochs"] is None and tr["epochs"] == len(res.losses)
    assert res.seconds >= budget
    assert tr["final_lr"] < 0.1 * cfg.lr  # the schedule reached (nearly) its end with the budget
    with pytest.raises(ConfigError, match="needs max_seconds"):
        train_network(robot, clips, TrainConfig(epochs=None, progress=False))
    with pytest.raises(ConfigError, match="max_seconds must be"):
        train_network(robot, clips, TrainConfig(max_seconds=-1.0, progress=False))


def test_cli_max_seconds_without_epochs(clips_dir, tmp_path, capsys) -> None:
    """`train --max-seconds S` (no --epochs) is stopped by the budget; with --epochs 1 (and a budget far
    beyond one epoch) the epochs end it."""
    budget, ample = 2.0, 600.0
    argv = ["train", "--robot", "g1", "--motions", str(clips_dir), "--no-progress", "--json"]
    code, doc, _ = _run(capsys, [*argv, "--out", str(tmp_path / "a.pt"), "--max-seconds", str(budget)])
    assert code == 0 and doc["stopped_by"] == "max_seconds" and doc["seconds"] >= budget
    code, doc, _ = _run(capsys, [*argv, "--out", str(tmp_path / "b.pt"), "--max-seconds", str(ample),
                                 "--epochs", "1"])
    assert code == 0 and doc["stopped_by"] == "epochs" and doc["epochs"] == 1 and doc["seconds"] < ample
