"""``gbc-mj motion info`` / ``motion sample`` through the CLI entry point (exit codes, JSON keys, files)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np
import pytest

from gbc_mj import cli
from gbc_mj.cli import motion as motion_cli
from gbc_mj.errors import GbcError

KEYS = {"format", "frames", "fps", "duration_s", "pose_dims", "gender", "problems",
        # what was detected about the file's skeleton (cli-contract "Additions: Motion input")
        "skeleton", "mapping", "up_axis", "forward_axis", "unit_scale_m", "height_m", "floor_offset_m", "warnings"}


def _run(argv, capsys):
    """gbc_mj.cli.main when every command module is importable, else the same dispatch for `motion` only."""
    try:
        cli.build_parser()
        code = cli.main(argv)
    except (ImportError, AttributeError):
        parser = cli._Parser(prog="gbc-mj")
        motion_cli.register(parser.add_subparsers(dest="command", required=True, parser_class=cli._Parser))
        args = parser.parse_args(argv)
        try:
            code = int(args.handler(args) or 0)
        except GbcError as exc:
            print(f"gbc-mj: error: {exc}", file=sys.stderr)
            code = 2
    out = capsys.readouterr()
    return code, out.out, out.err


def test_info_json_npz(tmp_path, capsys):
    p = tmp_path / "c_poses.npz"
    np.savez(p, poses=np.zeros((30, 156)), trans=np.zeros((30, 3)), betas=np.zeros(16),
             mocap_frame_rate=np.array(60.0), gender=np.bytes_(b"male"))
    code, out, _ = _run(["motion", "info", str(p), "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert set(d) == KEYS and d["format"] == "amass" and d["frames"] == 30 and d["fps"] == 60.0
    assert d["gender"] == "male" and d["pose_dims"] == 156 and d["problems"] == []
    assert d["duration_s"] == pytest.approx(29 / 60)


def test_info_bad_input_exit_2(tmp_path, capsys):
    p = tmp_path / "shape.npz"
    np.savez(p, betas=np.zeros(16))
    code, out, err = _run(["motion", "info", str(p), "--json"], capsys)
    assert code == 2 and out == "" and "shape.npz" in err and "poses" in err


def test_sample_writes_clips(tmp_path, capsys):
    out_dir = tmp_path / "samples"
    code, out, _ = _run(["motion", "sample", "--out", str(out_dir), "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    files = sorted(out_dir.glob("*_poses.npz"))
    assert d["count"] == len(files) >= 10 and "walk_poses.npz" in {f.name for f in files}
    code, out, _ = _run(["motion", "info", str(files[0]), "--json"], capsys)
    assert code == 0 and json.loads(out)["fps"] == 120.0


def test_argparse_usage_error():
    parser = argparse.ArgumentParser()
    motion_cli.register(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit):
        parser.parse_args(["motion", "sample"])  # --out is required


def test_console_script_module(tmp_path):
    p = tmp_path / "x.npz"
    np.savez(p, poses=np.zeros((3, 66)), trans=np.zeros((3, 3)), mocap_framerate=np.array(30.0))
    r = subprocess.run([sys.executable, "-m", "gbc_mj", "motion", "info", str(p), "--json"],
                       capture_output=True, text=True, timeout=120, check=False)
    if r.returncode == 1 and "No module named" in r.stderr:
        pytest.skip("other CLI command modules are not in place yet")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["pose_dims"] == 66
