"""The main job end to end: determinism across worker counts, SIGKILL + resume, fault isolation, bad output dirs."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _datasets import write_sample_dataset
from threadpoolctl import threadpool_info, threadpool_limits

from gbc_mj.cli import main

# Wall-clock fields differ between runs by nature; everything else must be byte-identical.
_VOLATILE_REPORT_KEYS = ("timings_s",)


def _small_dataset(root: Path, n_clips: int = 3, seconds: float = 2.0) -> Path:
    return write_sample_dataset(root, ["walk", "jump", "squat", "turn_left"][:n_clips],
                                lambda k: f"DS/subject{k % 2}", seconds)


def _digest_tree(out: Path) -> dict[str, str]:
    digests = {}
    for p in sorted(out.rglob("*")):
        if not p.is_file() or p.name.startswith("."):
            continue
        rel = p.relative_to(out).as_posix()
        if p.name == "manifest.json":
            data = json.loads(p.read_text())
            for k in ("seconds", "frames_per_s", "resumed_clips", "resumed_frames", "converted_clips",
                      "converted_frames"):  # this run's own work: differs between a resumed and a whole run
                data.pop(k, None)
            blob = json.dumps(data, sort_keys=True).encode()
        elif p.name.endswith(".report.json"):
            data = json.loads(p.read_text())
            for k in _VOLATILE_REPORT_KEYS:
                data.pop(k, None)
            blob = json.dumps(data, sort_keys=True).encode()
        else:
            blob = p.read_bytes()
        digests[rel] = hashlib.sha256(blob).hexdigest()
    return digests


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _small_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="module")
def reference_run(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref")
    assert main(["convert", "--input", str(dataset), "--out", str(out), "--workers", "1", "--flipped",
                 "--no-progress"]) == 0
    return out


def test_outputs_follow_the_contract(reference_run: Path) -> None:
    manifest = json.loads((reference_run / "manifest.json").read_text())
    assert set(manifest) >= {"clips", "totals", "seconds", "frames_per_s"}
    assert set(manifest["totals"]) == {"accepted", "rejected", "failed", "frames"}
    assert len(manifest["clips"]) == 3
    for entry in manifest["clips"]:
        assert set(entry) >= {"clip", "verdict", "reasons", "output", "report"}
        report = json.loads((reference_run / entry["report"]).read_text())
        assert report["clip"] == entry["clip"]
        assert set(report) >= {"clip", "verdict", "reasons", "frames", "fps", "robot", "checks", "retarget",
                               "contacts", "timings_s"}
        if entry["verdict"] == "accepted":
            assert (reference_run / entry["output"]).exists()
            assert (reference_run / entry["output"].replace(".pkl", "_flipped.pkl")).exists()
        else:
            assert entry["output"] is None
            assert entry["reasons"]


def test_one_and_two_workers_give_identical_files(dataset: Path, reference_run: Path, tmp_path: Path) -> None:
    import torch  # noqa: PLC0415 - torch is heavy: imported only by the test that needs it

    out = tmp_path / "two"
    saved = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with threadpool_limits(limits=2):
            assert main(["convert", "--input", str(dataset), "--out", str(out), "--workers", "2", "--flipped",
                         "--no-progress"]) == 0
            # the parent that forked the workers gives the caller its thread pools back
            assert torch.get_num_threads() == 2
            assert all(i["num_threads"] == 2 for i in threadpool_info())
    finally:
        torch.set_num_threads(saved)
    assert _digest_tree(out) == _digest_tree(reference_run)


def test_rerun_skips_up_to_date_clips(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "again"
    args = ["convert", "--input", str(dataset), "--out", str(out), "--workers", "1", "--no-progress", "--json"]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["resumed_clips"] == 3


@pytest.mark.parametrize("where", ["first", "middle", "last"])
def test_sigkill_then_resume_equals_uninterrupted(dataset: Path, reference_run: Path, tmp_path: Path,
                                                  where: str) -> None:
    """SIGKILL in the middle of the k-th file write (temp file done, rename pending), then rerun.

    Every output is written once, atomically, so the reference run made exactly as many writes as it has files;
    "last" dies while writing the manifest, after every clip is done.
    """
    writes = sum(1 for p in reference_run.rglob("*") if p.is_file())
    kill_at_write = {"first": 1, "middle": max(1, writes // 2), "last": writes}[where]
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "gbc_mj", "convert", "--input", str(dataset), "--out", str(out),
           "--workers", "1", "--flipped", "--no-progress"]
    env = {**os.environ, "MUJOCO_GL": "disable"}
    killed = subprocess.run(cmd, env={**env, "GBC_MJ_KILL_AT_WRITE": str(kill_at_write)}, capture_output=True,
                            check=False)
    assert killed.returncode == -signal.SIGKILL
    assert not (out / "manifest.json").exists()
    resumed = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    assert resumed.returncode == 0, resumed.stderr
    assert not list(out.rglob(".*.gbcmj-partial"))  # the killed write's temp file was cleaned up
    assert _digest_tree(out) == _digest_tree(reference_run)


def test_bad_clip_is_recorded_and_run_goes_on(dataset: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "mixed"
    _small_dataset(root, n_clips=1)
    (root / "DS" / "subject0" / "broken_poses.npz").write_bytes(b"PK\x03\x04 this is not a zip")
    np.savez(root / "DS" / "subject0" / "nan_poses.npz", poses=np.full((200, 156), np.nan),
             trans=np.zeros((200, 3)), mocap_framerate=120.0, betas=np.zeros(16), gender="male")
    out = tmp_path / "out"
    assert main(["convert", "--input", str(root), "--out", str(out), "--workers", "1", "--no-progress",
                 "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    verdicts = {e["clip"].split("/")[-1]: e for e in manifest["clips"]}
    assert verdicts["broken_poses"]["verdict"] == "failed"
    assert "broken_poses.npz" in verdicts["broken_poses"]["reasons"][0]
    assert verdicts["nan_poses"]["verdict"] == "failed"
    assert manifest["totals"]["failed"] == 2
    assert not list(out.rglob("broken_poses.pkl"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their permissions")
def test_unreadable_clip_is_recorded_as_failed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = _small_dataset(tmp_path / "ds", n_clips=2)
    locked = next(root.rglob("*.npz"))
    locked.chmod(0)
    try:
        assert main(["convert", "--input", str(root), "--out", str(tmp_path / "o"), "--workers", "1",
                     "--no-progress", "--json"]) == 0
    finally:
        locked.chmod(0o644)
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["totals"]["failed"] == 1 and len(manifest["clips"]) == 2


def test_unwritable_output_is_exit_2(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["convert", "--input", str(dataset), "--out", str(blocker / "sub"), "--no-progress"]) == 2
    assert "not writable" in capsys.readouterr().err


def test_missing_input_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["convert", "--input", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_polish_steps_flag_reaches_the_retarget_stage(dataset: Path, reference_run: Path, tmp_path: Path) -> None:
    """`--polish-steps 0` converts with the bare network: a different config hash, and every clip's keypoint
    error is higher than with the default Gauss-Newton step."""
    out = tmp_path / "bare"
    assert main(["convert", "--input", str(dataset), "--out", str(out), "--workers", "1", "--flipped",
                 "--polish-steps", "0", "--no-progress"]) == 0  # the reference run's flags but the step
    reports = sorted(reference_run.rglob("*.report.json"))
    assert reports
    for ref_path in reports:
        ref = json.loads(ref_path.read_text())
        bare = json.loads((out / ref_path.relative_to(reference_run)).read_text())
        assert bare["provenance"]["fingerprint"]["config"] != ref["provenance"]["fingerprint"]["config"]
        assert ref["retarget"]["keypoint_error_cm"]["mean"] < bare["retarget"]["keypoint_error_cm"]["mean"]
