"""convert --rerun {all,rejected,none} and --export F end to end; view REPORT builds a recording on demand."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _datasets import write_sample_dataset

from gbc_mj.cli import build_parser, main
from gbc_mj.export.formats import load_csv

RERUN = shutil.which("rerun")


def _dataset(root: Path) -> Path:
    """Three 2 s sample clips (a stand is accepted, a jump and a fast walk are rejected at the defaults)."""
    return write_sample_dataset(root, ("stand", "jump", "walk_fast"), lambda k: f"s{k % 2}")


def _verify(path: Path) -> None:
    if RERUN is None:
        pytest.skip("the rerun CLI is not on PATH")
    out = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 0, out.stdout + out.stderr


def _args(data: Path, out: Path) -> list[str]:
    return ["convert", "--input", str(data), "--out", str(out), "--workers", "1", "--no-progress",
            "--flipped", "--rerun", "rejected", "--export", "mjlab", "--export", "csv"]


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    root = tmp_path_factory.mktemp("conv")
    data = _dataset(root / "in")
    out = root / "out"
    assert main(_args(data, out)) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    return data, out, manifest


def test_rerun_flag_modes() -> None:
    p = build_parser()
    base = ["convert", "--out", "x"]
    assert p.parse_args(base + ["--rerun"]).rerun == "all"
    assert p.parse_args(base).rerun == "none"
    assert p.parse_args(base + ["--rerun", "rejected"]).rerun == "rejected"
    with pytest.raises(SystemExit) as exc:
        p.parse_args(base + ["--rerun", "some"])
    assert exc.value.code == 2


def test_rejected_mode_records_only_rejected_clips(converted: tuple[Path, Path, dict]) -> None:
    _, out, manifest = converted
    verdicts = {e["clip"]: e["verdict"] for e in manifest["clips"]}
    assert "accepted" in verdicts.values() and "rejected" in verdicts.values(), verdicts
    for e in manifest["clips"]:
        rrd = out / (e["report"].removesuffix(".report.json") + ".rrd")
        assert rrd.is_file() == (e["verdict"] == "rejected"), e["clip"]
        if rrd.is_file():
            _verify(rrd)
    _verify(out / "summary.rrd")


def test_exports_beside_every_accepted_pkl(converted: tuple[Path, Path, dict]) -> None:
    _, out, manifest = converted
    accepted = [e for e in manifest["clips"] if e["verdict"] == "accepted"]
    for e in accepted:
        for pkl in (out / e["output"], out / e["output"].replace(".pkl", "_flipped.pkl")):
            assert pkl.is_file()
            npz = np.load(pkl.with_name(pkl.stem + ".mjlab.npz"))
            meta = json.loads(str(npz["metadata"]))
            mirrored = " (mirrored)" if "flipped" in pkl.name else ""
            assert meta["robot"] == "g1" and meta["source"].endswith(".npz" + mirrored)
            assert npz["body_pos_w"].shape[:1] == npz["joint_pos"].shape[:1]
            meta_csv, cols, rows = load_csv(pkl.with_name(pkl.stem + ".csv"))
            assert meta_csv["robot_model_hash"] == meta["robot_model_hash"] and rows.shape[1] == len(cols)
    for e in manifest["clips"]:
        if e["verdict"] != "accepted":
            base = out / e["report"].removesuffix(".report.json")
            assert not base.with_name(base.name + ".mjlab.npz").exists()


def test_same_run_again_skips_every_clip(converted: tuple[Path, Path, dict],
                                         capsys: pytest.CaptureFixture) -> None:
    data, out, manifest = converted
    capsys.readouterr()
    assert main([*_args(data, out), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["resumed_clips"] == len(manifest["clips"])


def test_view_report_builds_a_recording_on_demand(converted: tuple[Path, Path, dict], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    data, out, manifest = converted
    accepted = next(e for e in manifest["clips"] if e["verdict"] == "accepted")
    report = out / accepted["report"]  # accepted: no .rrd in "rejected" mode, but a .pkl
    dest = tmp_path / "acc.rrd"
    assert main(["view", str(report), "--save", str(dest), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["kind"] == "gbc" and res["input"].endswith(".pkl")
    _verify(dest)
    rejected = next(e for e in manifest["clips"] if e["verdict"] == "rejected")
    report = out / rejected["report"]
    rrd = report.with_name(report.name.removesuffix(".report.json") + ".rrd")
    moved = tmp_path / "kept.rrd"
    rrd.rename(moved)  # a rejected clip without recording (as after --rerun none)
    try:
        assert main(["view", str(report), "--save", str(tmp_path / "x.rrd")]) == 2
        assert "--input" in capsys.readouterr().err
        dest = tmp_path / "rej.rrd"
        assert main(["view", str(report), "--save", str(dest), "--input", str(data), "--json"]) == 0
        res = json.loads(capsys.readouterr().out)
        assert res["kind"] == "source" and res["verdict"] == "rejected"
        _verify(dest)
    finally:
        moved.rename(rrd)
    dest = tmp_path / "own.rrd"  # with its recording present, the report opens that one
    assert main(["view", str(report), "--save", str(dest), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == "rrd" and dest.read_bytes() == rrd.read_bytes()
