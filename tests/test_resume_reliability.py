"""Issue 19 items 1-3 and 7: resume retries environment failures and verifies outputs, one live run per
``--out``, cleanup never touches a live run's files, reports store input-relative sources, honest rates."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _datasets import write_sample_dataset

import gbc_mj.export.gbc
import gbc_mj.pipeline
from gbc_mj.atomic import remove_partials
from gbc_mj.cli import main
from gbc_mj.errors import OutputInUse
from gbc_mj.lock import LOCK_NAME, FolderLock


def _dataset(root: Path, names: tuple[str, ...] = ("stand", "squat"), seconds: float = 2.0) -> Path:
    return write_sample_dataset(root, names, lambda k: f"DS/s{k}", seconds)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _dataset(tmp_path_factory.mktemp("ds"))


def _convert(capsys: pytest.CaptureFixture[str], dataset: Path, out: Path, *extra: str) -> dict:
    capsys.readouterr()
    assert main(["convert", "--input", str(dataset), "--out", str(out), "--workers", "1", "--no-progress",
                 "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def _by_clip(manifest: dict) -> dict[str, dict]:
    return {e["clip"]: e for e in manifest["clips"]}


def _report(out: Path, entry: dict) -> dict:
    return json.loads((out / entry["report"]).read_text())


def _enospc(*_args: object, **_kw: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# -- item 1: environment failures are retried ----------------------------------------------------------------

def test_disk_full_failures_are_retried_when_space_returns(dataset: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str],
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        m.setattr(gbc_mj.export.gbc, "atomic_write_bytes", _enospc)  # every .pkl write meets a full disk
        full = _convert(capsys, dataset, out)
    failed = {c: e for c, e in _by_clip(full).items() if e["verdict"] == "failed"}
    assert failed, "the planted disk-full must hit an accepted clip"
    for clip, e in failed.items():
        assert "No space left on device" in e["reasons"][0]
        assert e["reasons"][0].startswith(clip + ".npz: ")  # names the file (relative to --input)
        assert _report(out, e)["provenance"]["failure"] == "environment"
        assert not (out / f"{clip}.pkl").exists()
    again = _convert(capsys, dataset, out)  # space is back: the same command converts what failed
    assert again["resumed_clips"] == len(full["clips"]) - len(failed)
    for clip in failed:
        entry = _by_clip(again)[clip]
        assert entry["verdict"] == "accepted" and (out / entry["output"]).is_file()


def test_unwritable_report_is_not_trusted_later(dataset: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A disk that fills up at the report itself: the clip is failed in the manifest, and redone next time."""
    out = tmp_path / "out"
    real = gbc_mj.pipeline.atomic_write_text

    def full_for_reports(path: object, text: str) -> None:
        if str(path).endswith(".report.json"):
            _enospc()
        real(path, text)

    with monkeypatch.context() as m:
        m.setattr(gbc_mj.pipeline, "atomic_write_text", full_for_reports)
        full = _convert(capsys, dataset, out)
    assert full["totals"]["failed"] == len(full["clips"])
    assert all("cannot write" in e["reasons"][0] for e in full["clips"])
    assert not list(out.rglob("*.report.json"))
    again = _convert(capsys, dataset, out)
    assert again["resumed_clips"] == 0 and again["totals"]["failed"] == 0


def test_clip_whose_worker_died_is_retried(dataset: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    real = gbc_mj.pipeline.ClipProcessor._convert

    def die_on_squat(self: object, job: gbc_mj.pipeline.ClipJob, *a: object) -> object:
        if job.title.startswith("squat"):
            os._exit(9)  # a native crash / the OOM killer, as the pool sees it
        return real(self, job, *a)

    capsys.readouterr()
    with monkeypatch.context() as m:
        m.setattr(gbc_mj.pipeline.ClipProcessor, "_convert", die_on_squat)  # forked workers inherit it
        assert main(["convert", "--input", str(dataset), "--out", str(out), "--workers", "2", "--no-progress",
                     "--json"]) == 0
    died = _by_clip(json.loads(capsys.readouterr().out))["DS/s1/squat_poses"]
    assert died["verdict"] == "failed" and "worker process died" in died["reasons"][0]
    assert _report(out, died)["provenance"]["failure"] == "environment"
    again = _by_clip(_convert(capsys, dataset, out))["DS/s1/squat_poses"]
    assert again["verdict"] != "failed"


def test_input_failure_is_kept_only_while_its_fingerprint_holds(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    root = _dataset(tmp_path / "ds", names=("stand",))
    bad = root / "DS" / "s0" / "broken_poses.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip")
    out = tmp_path / "out"
    first = _convert(capsys, root, out)
    entry = _by_clip(first)["DS/s0/broken_poses"]
    assert entry["verdict"] == "failed" and _report(out, entry)["provenance"]["failure"] == "input"
    assert _convert(capsys, root, out)["resumed_clips"] == 2  # same input, tool, config: the verdict stands
    assert _convert(capsys, root, out, "--fps", "40")["resumed_clips"] == 0  # another config: tried again
    bad.write_bytes(b"PK\x03\x04 still not a zip")
    assert _convert(capsys, root, out, "--fps", "40")["resumed_clips"] == 1  # another input: tried again


# -- item 2: outputs are verified on resume ------------------------------------------------------------------

@pytest.mark.parametrize("damage", ["truncate", "same_size"])
def test_damaged_output_is_converted_again(dataset: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str], damage: str) -> None:
    out = tmp_path / "out"
    first = _convert(capsys, dataset, out, "--flipped")
    entry = next(e for e in first["clips"] if e["verdict"] == "accepted")
    pkl = out / entry["output"]
    original = pkl.read_bytes()
    rec = _report(out, entry)["provenance"]["outputs"]
    assert set(rec) == {pkl.name, pkl.name.replace(".pkl", "_flipped.pkl")}
    assert rec[pkl.name]["bytes"] == len(original) and len(rec[pkl.name]["sha256"]) == 64
    if damage == "truncate":
        pkl.write_bytes(original[:100])
    else:
        pkl.write_bytes(original[:-1] + bytes([original[-1] ^ 0xFF]))
    again = _convert(capsys, dataset, out, "--flipped")
    assert again["resumed_clips"] == len(first["clips"]) - 1
    assert pkl.read_bytes() == original


# -- item 3: one live run per output folder; cleanup spares live runs' files ---------------------------------

def _holder(out: Path) -> subprocess.Popen[str]:
    code = ("import sys, time; from gbc_mj.lock import FolderLock; FolderLock(sys.argv[1]).acquire(); "
            "print('held', flush=True); time.sleep(120)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_second_run_into_a_held_folder_exits_2_naming_the_pid(dataset: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    proc = _holder(out)
    try:
        capsys.readouterr()
        assert main(["convert", "--input", str(dataset), "--out", str(out), "--workers", "1",
                     "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"pid {proc.pid}" in err[0] and str(out) in err[0]
        assert not list(out.rglob("*.report.json"))  # nothing written into the held folder
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    # the holder died without cleaning up: its lock file is stale and is taken over
    assert (out / LOCK_NAME).read_text().strip() == str(proc.pid)
    manifest = _convert(capsys, dataset, out)
    assert manifest["totals"]["failed"] == 0
    assert not (out / LOCK_NAME).exists()  # released at the end


def test_stale_lock_file_of_a_dead_pid_is_taken_over(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).write_text(f"{dead.pid}\n")
    with FolderLock(out) as lock:
        assert lock.previous_pid == dead.pid
        assert (out / LOCK_NAME).read_text().strip() == str(os.getpid())


def test_cleanup_never_touches_a_live_run_s_temp_files(tmp_path: Path) -> None:
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        nested = tmp_path / "out" / "nested_run"  # a live run writing into a folder inside ours
        nested.mkdir(parents=True)
        mine = nested / f".walk.pkl.pid{live.pid}.k2j4h1x9.gbcmj-partial"
        stale = nested / f".walk.report.json.pid{dead.pid}.a8s7d6f5.gbcmj-partial"
        legacy = nested / ".old.pkl.q1w2e3r4.gbcmj-partial"  # written before temp names carried a pid
        for p in (mine, stale, legacy):
            p.write_bytes(b"in flight")
        assert remove_partials(tmp_path / "out") == 2
        assert mine.exists() and not stale.exists() and not legacy.exists()
    finally:
        live.kill()
        live.wait()


def test_lock_waits_for_nobody_after_release(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with FolderLock(out):
        pass
    t = time.perf_counter()
    with FolderLock(out) as again:
        assert again.previous_pid is None
    assert time.perf_counter() - t < 1.0


# -- item 7: relative sources, skipped clips and the rate of the work done -----------------------------------

def test_sources_are_relative_and_an_all_skipped_run_reports_no_work(
        dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    first = _convert(capsys, dataset, out)
    for e in first["clips"]:
        source = _report(out, e)["provenance"]["source"]
        assert source == e["clip"] + ".npz" and not Path(source).is_absolute()
        assert str(dataset) not in json.dumps(_report(out, e))
    assert first["converted_clips"] == len(first["clips"]) and first["resumed_clips"] == 0
    assert first["converted_frames"] == first["totals"]["frames"] > 0
    again = _convert(capsys, dataset, out)
    assert again["resumed_clips"] == len(first["clips"]) and again["converted_clips"] == 0
    assert again["resumed_frames"] == first["totals"]["frames"] == again["totals"]["frames"]
    assert again["converted_frames"] == 0 and again["frames_per_s"] == 0.0


def test_without_flock_a_live_pid_in_the_lock_file_holds_the_folder(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the file system has no flock (ENOLCK), the pid in the lock file decides."""
    fcntl = pytest.importorskip("fcntl")

    def no_flock(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(fcntl, "flock", no_flock)
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        out = tmp_path / "out"
        out.mkdir()
        (out / LOCK_NAME).write_text(f"{live.pid}\n")
        with pytest.raises(OutputInUse, match=f"pid {live.pid}"):
            FolderLock(out).acquire()
    finally:
        live.kill()
        live.wait()
    with FolderLock(out) as lock:  # its holder is gone now
        assert lock.previous_pid == live.pid
