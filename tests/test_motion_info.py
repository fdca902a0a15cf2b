"""``motion info`` reports what was detected; AMASS variants (plain SMPL, SMPL-X); the BVH CLI overrides."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from test_bvh_skeletons import write_skeleton_bvh

from gbc_mj.config import load_pipeline_config
from gbc_mj.errors import ConfigError
from gbc_mj.load.amass import load_amass
from gbc_mj.load.bvh import BvhConfig
from gbc_mj.load.motion import discover_motions, motion_info
from gbc_mj.smpl_joints import BODY_JOINT_NAMES

KEYS = ("skeleton", "mapping", "up_axis", "unit_scale_m", "height_m", "floor_offset_m", "warnings")


def _amass(path, width, **extra):
    rng = np.random.default_rng(1)
    t = 30
    d = {
        "poses": rng.normal(scale=0.2, size=(t, width)),
        "trans": np.zeros((t, 3)) + [0, 0, 0.9],
        "betas": np.zeros(16),
        **extra,
    }
    np.savez(path, **d)
    return path


@pytest.mark.parametrize(
    "width, label, extra",
    [
        (72, "smpl", {"mocap_framerate": np.array(60.0), "gender": "neutral"}),
        (
            165,
            "smplx",
            {
                "mocap_frame_rate": np.array(120.0),
                "gender": np.bytes_(b"male"),
                "surface_model_type": "smplx",
            },
        ),
        (156, "smplh", {"mocap_framerate": np.array(120.0), "gender": np.array("female")}),
    ],
)
def test_amass_variants_and_info(tmp_path, width, label, extra):
    p = _amass(tmp_path / f"w{width}_poses.npz", width, **extra)
    m = load_amass(p, target_fps=None)
    np.testing.assert_array_equal(m.pose_body_aa.reshape(30, 63), np.load(p)["poses"][:, 3:66])
    info = motion_info(p)
    assert all(k in info for k in KEYS)
    assert info["skeleton"] == label and info["up_axis"] == "z" and info["unit_scale_m"] == 1.0
    assert info["mapping"] == {n: n for n in BODY_JOINT_NAMES}
    assert info["gender"] in ("male", "female", "neutral")


def test_bvh_info_keys_and_overrides(tmp_path):
    p = tmp_path / "asf.bvh"
    write_skeleton_bvh(p, "asf", up="z", unit=0.0254)
    info = motion_info(p)
    assert info["skeleton"] == "asf" and info["up_axis"] == "z" and info["unit_scale_m"] == 0.0254
    assert info["mapping"]["L_Knee"] == "ltibia" and 1.5 < info["height_m"] < 1.9
    forced = motion_info(p, cfg=BvhConfig(up="y", scale=0.01))
    assert forced["up_axis"] == "y" and forced["unit_scale_m"] == 0.01


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "gbc_mj", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_cli_motion_info_json_and_bad_map(tmp_path):
    p = tmp_path / "mixamo.bvh"
    write_skeleton_bvh(p, "mixamo", unit=0.01)
    r = _cli("motion", "info", str(p), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["skeleton"] == "mixamo" and info["mapping"]["L_Thorax"] == "mixamorig:LeftShoulder"
    mp = tmp_path / "map.toml"
    mp.write_text('L_Knee = "nope"\n')
    r = _cli("motion", "info", str(p), "--bvh-map", str(mp))
    assert r.returncode == 2 and "nope" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    mp.write_text('Knee = "mixamorig:LeftLeg"\n')
    r = _cli("motion", "info", str(p), "--bvh-map", str(mp))
    assert r.returncode == 2 and "unknown SMPL joint 'Knee'" in r.stderr
    r = _cli("motion", "info", str(p), "--bvh-scale", "2", "--bvh-up", "z", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["up_axis"] == "z"


def test_pipeline_bvh_table(tmp_path):
    mp = tmp_path / "joints.toml"
    mp.write_text('Neck = "Neck"\n')
    cfg_file = tmp_path / "pipe.toml"
    cfg_file.write_text('[bvh]\nup = "z"\nscale = 0.01\nmap = "joints.toml"\n')
    cfg = load_pipeline_config(cfg_file)
    assert cfg.bvh.up == "z" and cfg.bvh.scale == 0.01 and cfg.bvh.map == {"Neck": "Neck"}
    assert cfg.hash() != load_pipeline_config(tmp_path / "pipe.toml", bvh=BvhConfig()).hash()
    cfg_file.write_text('[bvh]\nup = "w"\n')
    with pytest.raises(ConfigError, match="up axis"):
        load_pipeline_config(cfg_file)


def test_unmappable_bvh_cli_and_batch(tmp_path):
    """motion info exits 2 with one line naming the file once; in a batch the clip is a failed record."""
    src = tmp_path / "in"
    src.mkdir()
    p = src / "snake.bvh"
    chain = "".join(
        f"JOINT s{i}\n{{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(5)
    )
    p.write_text(
        "HIERARCHY\nROOT base\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation "
        "Xrotation Yrotation\n"
        + chain
        + "End Site\n{\nOFFSET 0 5 0\n}\n"
        + "}\n" * 6
        + "MOTION\nFrames: 60\nFrame Time: 0.01\n"
        + "\n".join(" ".join(["0"] * 21) for _ in range(60))
        + "\n"
    )
    r = _cli("motion", "info", str(p))
    lines = r.stderr.strip().splitlines()
    assert (
        r.returncode == 2 and len(lines) == 1 and lines[0].count("snake.bvh") == 1 and "--bvh-map" in lines[0]
    )
    write_skeleton_bvh(src / "ok.bvh", "cmu", frames=180)
    out = tmp_path / "out"
    r = _cli("convert", "--input", str(src), "--out", str(out), "--workers", "1", "--no-progress", "--json")
    assert r.returncode == 0, r.stderr
    clips = {c["clip"]: c for c in json.loads(r.stdout)["clips"]}
    bad = next(c for k, c in clips.items() if "snake" in k)
    assert bad["verdict"] == "failed" and "L_Hip" in bad["reasons"][0] and "--bvh-map" in bad["reasons"][0]
    ok = next(c for k, c in clips.items() if "ok" in k)
    assert ok["verdict"] in ("accepted", "rejected")
    rep = json.loads((out / ok["report"]).read_text())
    assert rep["provenance"]["source_skeleton"]["skeleton"] == "cmu"  # what the loader detected
    assert 0.0 <= rep["contacts"]["sim_vs_human_agreement"] <= 1.0  # simulator vs human-source stance
    kp, kpf = rep["retarget"]["keypoint_error_cm"], rep["retarget"]["final_keypoint_error_cm"]
    assert kpf["mean"] > 0 and kpf["max"] >= kpf["p95"] >= kpf["median"] and kp["mean"] > 0


def test_discovery_duration_reads_headers_only(tmp_path):
    """--min-duration reads clip lengths from .npy headers: a header declaring 1e9 frames is not unpacked."""
    def npy(shape, payload=b""):
        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
        return buf.getvalue() + payload

    p = tmp_path / "bomb_poses.npz"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("poses.npy", npy((10**9, 156)))  # 1.2 TB declared, nothing behind it
        zf.writestr("trans.npy", npy((10**9, 3)))
        zf.writestr("mocap_framerate.npy", npy((), np.float64(120.0).tobytes()))
    _amass(tmp_path / "short_poses.npz", 72, mocap_framerate=np.array(60.0))  # 30 frames: 0.48 s
    d = discover_motions(tmp_path, min_duration_s=1.0)
    assert [e.path.name for e in d.entries] == ["bomb_poses.npz"]  # kept: the loader's limits refuse it
    assert [s.path.name for s in d.skipped] == ["short_poses.npz"]
