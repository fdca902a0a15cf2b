"""Issue 19 items 4, 5 and 15: hostile and malformed inputs are bad input (exit 2, one line on stderr naming
the file; a ``failed`` clip naming it in a batch), resource bombs are refused before any data is read,
``view`` without a display says to use ``--save``, and the docs point only at files a fresh clone has."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from test_bvh import tiny_bvh

from gbc_mj.cli import main
from gbc_mj.errors import InvalidMotion
from gbc_mj.load.amass import AmassConfig, load_amass
from gbc_mj.samples import sample_clips

REPO = Path(__file__).resolve().parents[1]


def _cli(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """The real console entry point (its own logging setup), as a user runs it."""
    env = {**os.environ, "MUJOCO_GL": "disable"}
    return subprocess.run([sys.executable, "-m", "gbc_mj", *argv], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=300, check=False)


def _one_error_line(proc: subprocess.CompletedProcess[str], name: str) -> str:
    """Exit 2 and exactly one stderr line naming ``name``: no INFO/WARNING lines or progress bar before it."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("gbc-mj: error: ") and name in lines[0], lines[0]
    assert proc.stdout == ""
    return lines[0]


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _write_npz(path: Path, members: dict[str, tuple[bytes, int]]) -> Path:
    """An npz written member by member: each is a .npy header followed by ``n`` zero bytes (deflated), so a
    bomb of any unpacked size costs a few MB of memory and a second to build."""
    zeros = bytes(1 << 20)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, (header, nbytes) in members.items():
            with zf.open(key + ".npy", "w", force_zip64=True) as fh:
                fh.write(header)
                left = nbytes
                while left > 0:
                    fh.write(zeros[:min(left, len(zeros))])
                    left -= len(zeros)
    return path


def _small_members(frames: int = 60) -> dict[str, tuple[bytes, int]]:
    return {"poses": (_npy_header((frames, 156)), frames * 156 * 8),
            "trans": (_npy_header((frames, 3)), frames * 24), "mocap_framerate": (_npy_header(()), 8)}


@pytest.fixture(scope="module")
def zip_bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """~0.3 MB on disk, 300 MiB unpacked: the issue's 967 KB -> 1 GB file, scaled down."""
    rows = (300 << 20) // (156 * 8)
    members = {**_small_members(), "poses": (_npy_header((rows, 156)), rows * 156 * 8)}
    return _write_npz(tmp_path_factory.mktemp("bomb") / "bomb_poses.npz", members)


@pytest.fixture(scope="module")
def header_bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A header declaring 1.56e12 float64 values (12.5 TB) over a few bytes of data."""
    members = {**_small_members(), "poses": (_npy_header((10_000_000_000, 156)), 4096)}
    return _write_npz(tmp_path_factory.mktemp("hdr") / "huge_poses.npz", members)


# -- item 4: resource bombs ----------------------------------------------------------------------------------

def test_zip_bomb_is_refused_before_unpacking(zip_bomb: Path) -> None:
    assert zip_bomb.stat().st_size < 2 << 20
    t = time.perf_counter()
    with pytest.raises(InvalidMotion, match=r"bomb_poses\.npz: key 'poses' unpacks to 300\.0 MiB; at most"):
        load_amass(zip_bomb)
    assert time.perf_counter() - t < 1.0  # nothing was inflated


def test_header_claiming_terabytes_is_refused_unread(header_bomb: Path) -> None:
    with pytest.raises(InvalidMotion, match=r"huge_poses\.npz: key 'poses' declares shape \(10000000000,"):
        load_amass(header_bomb)
    proc = _cli("motion", "info", str(header_bomb))
    _one_error_line(proc, "huge_poses.npz")
    assert "MemoryError" not in proc.stderr and "Traceback" not in proc.stderr


def test_compression_ratio_and_limits_are_configurable(tmp_path: Path) -> None:
    rows = (20 << 20) // (156 * 8)  # 20 MiB of zeros: under the size limits, but 1000x compressed
    members = {**_small_members(), "poses": (_npy_header((rows, 156)), rows * 156 * 8)}
    ratio = _write_npz(tmp_path / "ratio_poses.npz", members)
    with pytest.raises(InvalidMotion, match=r"key 'poses' unpacks [\d,]+x .*max_compression_ratio"):
        load_amass(ratio)
    ok = tmp_path / "ok_poses.npz"
    arrays = dict(sample_clips()["stand"])
    np.savez(ok, **arrays)
    assert load_amass(ok).num_frames > 0
    with pytest.raises(InvalidMotion, match=r"max_array_bytes"):
        load_amass(ok, cfg=AmassConfig(max_array_bytes=1024))
    with pytest.raises(InvalidMotion, match=r"max_total_bytes"):
        load_amass(ok, cfg=AmassConfig(max_total_bytes=4096))


def test_declared_shape_larger_than_the_stored_bytes_is_corrupt(tmp_path: Path) -> None:
    members = {**_small_members(), "poses": (_npy_header((600, 156)), 60 * 156 * 8)}
    with pytest.raises(InvalidMotion, match=r"declares shape \(600, 156\) .* truncated or corrupt"):
        load_amass(_write_npz(tmp_path / "short_poses.npz", members))


def test_bombs_in_a_batch_are_failed_clips_naming_the_file(zip_bomb: Path, header_bomb: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "in"
    root.mkdir()
    for p in (zip_bomb, header_bomb):
        (root / p.name).write_bytes(p.read_bytes())
    assert main(["convert", "--input", str(root), "--out", str(tmp_path / "out"), "--workers", "1",
                 "--no-progress", "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    by = {e["clip"]: e for e in manifest["clips"]}
    assert by["bomb_poses"]["verdict"] == by["huge_poses"]["verdict"] == "failed"
    assert by["bomb_poses"]["reasons"][0].startswith("bomb_poses.npz: key 'poses' unpacks to")
    assert by["huge_poses"]["reasons"][0].startswith("huge_poses.npz: key 'poses' declares shape")


# -- item 5: each bad-input case exits 2 with one line naming the file ---------------------------------------

@pytest.fixture(scope="module")
def negative_frames_bvh(tmp_path_factory: pytest.TempPathFactory) -> Path:
    text = re.sub(r"Frames:\s*\d+", "Frames: -5", tiny_bvh())
    path = tmp_path_factory.mktemp("bvh") / "negative.bvh"
    path.write_text(text)
    return path


def test_bvh_with_negative_frame_count_is_bad_input_everywhere(negative_frames_bvh: Path,
                                                               tmp_path: Path) -> None:
    _one_error_line(_cli("motion", "info", str(negative_frames_bvh)), "negative.bvh")
    _one_error_line(_cli("convert", "--input", str(negative_frames_bvh), "--out", str(tmp_path / "o"),
                         "--method", "ik"), "negative.bvh")


def test_single_file_convert_whose_clip_fails_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "data" / "broken_poses.npz"
    bad.parent.mkdir()
    bad.write_bytes(b"PK\x03\x04 not a zip at all")
    line = _one_error_line(_cli("convert", "--input", str(bad), "--out", str(tmp_path / "o")), str(bad))
    assert "not a readable .npz" in line
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())  # the record is still written
    assert manifest["totals"]["failed"] == 1


def test_robot_config_without_feet_is_refused_up_front(tmp_path: Path) -> None:
    text = (REPO / "models" / "g1" / "robot.toml").read_text()
    text = re.sub(r"\[\[feet\]\].*?(?=\[\[mapping\]\])", "", text, flags=re.S)
    text = re.sub(r"(?m)^checkpoint = .*$", "", text)
    xacro = str(REPO / "models" / "g1" / "g1.urdf.xacro")
    text = text.replace('description = "g1.urdf.xacro"', f'description = "{xacro}"')
    assert "[[feet]]" not in text and "[[mapping]]" in text
    cfg = tmp_path / "nofeet.toml"
    cfg.write_text(text)
    _one_error_line(_cli("robot", "info", xacro, "--config", str(cfg)), "nofeet.toml")
    clip = tmp_path / "stand_poses.npz"
    np.savez(clip, **dict(sample_clips()["stand"]))
    line = _one_error_line(_cli("convert", "--robot", xacro, "--config", str(cfg), "--method", "ik",
                                "--input", str(clip), "--out", str(tmp_path / "o")), "nofeet.toml")
    assert "feet" in line and "ValueError" not in line


def test_motion_sample_onto_an_existing_file_is_exit_2(tmp_path: Path) -> None:
    existing = tmp_path / "taken.npz"
    existing.write_bytes(b"mine")
    _one_error_line(_cli("motion", "sample", "--out", str(existing)), "taken.npz")
    assert existing.read_bytes() == b"mine"


# -- item 15: view without a display; docs a fresh clone can follow ------------------------------------------

@pytest.fixture()
def rrd(tmp_path: Path) -> Path:
    path = tmp_path / "clip.rrd"
    path.write_bytes(b"RRF2" + bytes(16))
    return path


def test_view_without_a_display_exits_2_pointing_at_save(rrd: Path, capsys: pytest.CaptureFixture[str],
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(rrd)]) == 2
    err = capsys.readouterr().err
    assert "clip.rrd" in err and "--save" in err
    assert main(["view", str(rrd), "--save", str(rrd.with_name("copy.rrd"))]) == 0  # no display needed


def test_view_whose_viewer_fails_at_once_exits_2(rrd: Path, capsys: pytest.CaptureFixture[str],
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DISPLAY", ":99")
    false = shutil.which("false")
    if false is None:
        pytest.skip("no `false` executable")
    monkeypatch.setattr("gbc_mj.cli.view.shutil.which", lambda name: false)
    assert main(["view", str(rrd)]) == 2
    err = capsys.readouterr().err
    assert "exited with status 1" in err and "--save" in err


def test_docs_and_help_point_only_at_files_a_fresh_clone_has() -> None:
    texts = {"README.md": (REPO / "README.md").read_text()}
    texts.update({f"docs/{p.name}": p.read_text() for p in sorted((REPO / "docs").glob("*.md"))})
    commands: tuple[tuple[str, ...], ...] = ((), ("convert",), ("validate",), ("view",), ("motion",),
                                             ("robot",))
    helps = [_cli(*cmd, "--help") for cmd in commands]
    texts.update({f"--help {i}": h.stdout for i, h in enumerate(helps)})
    for where, text in texts.items():
        assert not re.search(r"\bshared/", text), f"{where} points at a shared/ file a fresh clone lacks"
    assert "torch.load(" in texts["README.md"]


def test_outputs_load_with_plain_torch_load(tmp_path: Path) -> None:
    """What the README promises: ``torch.load(path, map_location="cpu")``, torch's default weights_only."""
    clip = tmp_path / "in" / "stand_poses.npz"
    clip.parent.mkdir()
    np.savez(clip, **dict(sample_clips()["stand"]))
    assert main(["convert", "--input", str(clip.parent), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--no-progress"]) == 0
    pkl = next((tmp_path / "o").rglob("*.pkl"))
    data = torch.load(pkl, map_location="cpu")
    assert data["actions"].shape[1] == len(data["dof_names"]) and isinstance(data["fps"], float)
