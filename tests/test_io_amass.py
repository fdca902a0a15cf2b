"""AMASS-layout npz loading, validation, NaN repair, dispatch and dataset discovery (synthetic files)."""

from __future__ import annotations

import numpy as np
import pytest

from gbc_mj.errors import InvalidMotion
from gbc_mj.load.amass import AmassConfig, load_amass
from gbc_mj.load.motion import discover_motions, load_motion, motion_info
from gbc_mj.transforms import quat_angle_between, rotvec_to_quat


def _write(path, *, t=40, width=156, fps=120.0, fps_key="mocap_framerate", gender="female", seed=0, **over):
    rng = np.random.default_rng(seed)
    d = {"poses": rng.normal(scale=0.3, size=(t, width)), "trans": np.cumsum(rng.normal(scale=0.01, size=(t, 3)), 0),
         "betas": rng.normal(size=16), fps_key: np.array(fps), "gender": gender, "dmpls": np.zeros((t, 8))}
    d.update(over)
    d = {k: v for k, v in d.items() if v is not None}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **d)
    return path


def test_load_smplh_bytes_gender(tmp_path):
    p = _write(tmp_path / "a_poses.npz", gender=np.bytes_(b"female"))
    m = load_amass(p, target_fps=None, cfg=AmassConfig(load_hands=True))
    raw = np.load(p)["poses"]
    assert m.gender == "female" and m.source_fps == 120.0 and m.num_frames == 40
    np.testing.assert_array_equal(m.root_orient_aa, raw[:, :3])
    np.testing.assert_array_equal(m.pose_body_aa.reshape(40, 63), raw[:, 3:66])
    np.testing.assert_array_equal(m.pose_hand_aa.reshape(40, 90), raw[:, 66:])
    assert m.betas.shape == (16,) and m.problems == ()
    m50 = load_amass(p)
    assert m50.fps == pytest.approx(50.0) and m50.source_fps == 120.0
    assert m50.num_frames == int(np.floor(39 * 50 / 120)) + 1


@pytest.mark.parametrize("width, hands", [(66, False), (165, True)])
def test_other_widths_and_fps_key(tmp_path, width, hands):
    p = _write(tmp_path / "b.npz", width=width, fps_key="mocap_frame_rate", gender="male")
    m = load_amass(p, target_fps=None, cfg=AmassConfig(load_hands=True))
    assert m.gender == "male" and (m.pose_hand_aa is not None) == hands
    assert load_amass(p, target_fps=None).pose_hand_aa is None  # hands are opt-in (upstream: no hands)
    if width == 165:  # SMPL-X: hands come after jaw (3) and eyes (6)
        np.testing.assert_array_equal(m.pose_hand_aa.reshape(40, 90), np.load(p)["poses"][:, 75:])


@pytest.mark.parametrize("over, match", [
    ({"poses": None}, "missing key 'poses'"),
    ({"trans": None}, "missing key 'trans'"),
    ({"poses": np.zeros((40, 70))}, "'poses' has shape"),
    ({"poses": np.zeros((1, 156)), "trans": np.zeros((1, 3))}, "at least 2"),
    ({"trans": np.zeros((39, 3))}, "'trans' has shape"),
    ({"mocap_framerate": np.array(0.0)}, "'mocap_framerate' = 0"),
    ({"mocap_framerate": np.array(-5.0)}, "mocap_framerate"),
    ({"mocap_framerate": np.array(5000.0)}, "mocap_framerate"),
    ({"mocap_framerate": np.array(np.nan)}, "mocap_framerate"),
    ({"mocap_framerate": None}, "missing key 'mocap_framerate'"),
    ({"betas": np.full(16, np.inf)}, "'betas'"),
])
def test_bad_input_names_file_and_key(tmp_path, over, match):
    p = _write(tmp_path / "bad.npz", **over)
    with pytest.raises(InvalidMotion, match=match) as ei:
        load_amass(p)
    assert "bad.npz" in str(ei.value)


def test_corrupt_and_truncated_files(tmp_path):
    p = _write(tmp_path / "ok.npz")
    data = p.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    for name in ("trunc.npz", "junk.npz", "missing.npz"):
        with pytest.raises(InvalidMotion, match=name):
            load_amass(tmp_path / name)
    np.savez(tmp_path / "obj.npz", poses=np.array([object()], dtype=object))
    with pytest.raises(InvalidMotion, match="'poses'"):
        load_amass(tmp_path / "obj.npz")


def test_nan_short_gap_repaired_by_slerp(tmp_path):
    t = 60
    ang = np.linspace(0.0, 1.0, t)
    poses = np.zeros((t, 156))
    poses[:, 0] = ang  # root about x, uniform rate
    poses[20:23, 0] = np.nan
    trans = np.stack((np.linspace(0, 1, t), np.zeros(t), np.ones(t)), 1)
    trans[40, 1] = np.inf
    p = _write(tmp_path / "gap.npz", t=t, poses=poses, trans=trans)
    m = load_amass(p, target_fps=None)
    assert len(m.problems) == 2 and "poses" in m.problems[0] and "20..22" in m.problems[0]
    np.testing.assert_allclose(m.root_orient_aa[:, 0], ang, atol=1e-12)
    np.testing.assert_allclose(m.trans_w[40], [trans[40, 0], 0.0, 1.0])
    assert np.isfinite(m.pose_body_aa).all()
    info = motion_info(p)
    assert info["problems"] == list(m.problems)


def test_nan_long_gap_rejected(tmp_path):
    poses = np.zeros((100, 156))
    poses[10:40] = np.nan  # 30 frames = 0.25 s at 120 Hz > 0.1 s
    p = _write(tmp_path / "long.npz", t=100, poses=poses)
    with pytest.raises(InvalidMotion, match="'poses' has 30 consecutive"):
        load_amass(p)
    assert load_amass(p, cfg=AmassConfig(max_gap_s=0.5)).problems
    assert load_motion(p, 50.0, AmassConfig(max_gap_s=0.5)).problems  # a bare stage config is accepted
    all_nan = _write(tmp_path / "all.npz", t=10, trans=np.full((10, 3), np.nan))
    with pytest.raises(InvalidMotion, match="no finite frame"):
        load_amass(all_nan)


def test_slerp_repair_takes_short_arc(tmp_path):
    poses = np.zeros((5, 66))
    poses[0, 2], poses[4, 2] = 3.0, -3.0  # ±3 rad about z: 0.28 rad apart through π
    poses[1:4] = np.nan
    m = load_amass(_write(tmp_path / "arc.npz", t=5, width=66, poses=poses), target_fps=None)
    q = rotvec_to_quat(m.root_orient_aa)
    steps = quat_angle_between(q[1:], q[:-1])
    np.testing.assert_allclose(steps, steps[0], atol=1e-9)
    assert steps.sum() == pytest.approx(2 * np.pi - 6.0, abs=1e-9)


def test_motion_info_and_dispatch(tmp_path):
    p = _write(tmp_path / "c.npz", gender="neutral")
    info = motion_info(p)
    base = {k: info[k] for k in ("format", "frames", "fps", "duration_s", "pose_dims", "gender", "problems")}
    assert base == {"format": "amass", "frames": 40, "fps": 120.0, "duration_s": pytest.approx(39 / 120),
                    "pose_dims": 156, "gender": "neutral", "problems": []}
    assert info["skeleton"] == "smplh" and info["up_axis"] == "z" and info["floor_offset_m"] == 0.0
    assert load_motion(p, 30.0).fps == pytest.approx(30.0)
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(InvalidMotion, match="unsupported"):
        load_motion(tmp_path / "x.txt")


def test_discover_motions(tmp_path):
    r = tmp_path / "amass"
    _write(r / "ACCAD" / "Female1Walking_c3d" / "B3 - walk1_poses.npz")
    _write(r / "ACCAD" / "Female1Walking_c3d" / "A1 - stand_poses.npz", t=10)
    np.savez(r / "ACCAD" / "Female1Walking_c3d" / "shape.npz", betas=np.zeros(16), gender="female")
    _write(r / "CMU" / "01" / "01_01_poses.npz")
    _write(r / "CMU" / "02" / "deep" / "02_01_poses.npz")
    (r / "CMU" / "01" / "notes.txt").write_text("x")
    found, skipped = discover_motions(r)
    rels = [(e.rel_dir, e.title) for e in found]
    assert rels == [("ACCAD/Female1Walking_c3d", "A1 - stand_poses"), ("ACCAD/Female1Walking_c3d", "B3 - walk1_poses"),
                    ("CMU/01", "01_01_poses"), ("CMU/02/deep", "02_01_poses")]
    assert [s.path.name for s in skipped] == ["shape.npz"] and "no 'poses'" in skipped[0].reason
    acc, _ = discover_motions(r, include=["ACCAD/*"])
    assert {e.title for e in acc} == {"A1 - stand_poses", "B3 - walk1_poses"}
    cmu, _ = discover_motions(r, include=["CMU"], exclude=["CMU/02"])
    assert [e.title for e in cmu] == ["01_01_poses"]
    long, sk = discover_motions(r, min_duration_s=0.2)
    assert "A1 - stand_poses" not in {e.title for e in long}
    assert any("shorter than" in s.reason for s in sk)
    one, _ = discover_motions(r / "CMU" / "01" / "01_01_poses.npz")
    assert [(e.rel_dir, e.title) for e in one] == [("", "01_01_poses")]
    with pytest.raises(InvalidMotion):
        discover_motions(tmp_path / "nope")
