"""BVH import: parsing, units, Y-up -> Z-up, rest-pose (A-pose vs T-pose) handling, CMU clips' plausibility."""

from __future__ import annotations

import re

import numpy as np
import pytest

from gbc_mj.errors import InvalidMotion
from gbc_mj.human.fk import human_fk, motion_fk
from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.load.bvh import _R_YUP_TO_ZUP, _parse, bvh_fk, load_bvh
from gbc_mj.load.motion import motion_info
from gbc_mj.transforms import quat_rotate, quat_rotate_inverse, rotvec_to_mat

ROT_ZXY = "CHANNELS 3 Zrotation Xrotation Yrotation"
ROT_XYZ = "CHANNELS 3 Xrotation Yrotation Zrotation"


def _leg(side: str, sx: float) -> str:
    return f"""JOINT {side}UpLeg
  {{ OFFSET {sx * 9} -8 0
    {ROT_XYZ if side == 'Left' else ROT_ZXY}
    JOINT {side}Leg
    {{ OFFSET 0 -42 0
      {ROT_ZXY}
      JOINT {side}Foot
      {{ OFFSET 0 -41 0
        {ROT_ZXY}
        JOINT {side}ToeBase
        {{ OFFSET 0 -5 12
          {ROT_ZXY}
          End Site
          {{ OFFSET 0 0 5 }}
        }}
      }}
    }}
  }}"""


def _arm(side: str, sx: float) -> str:  # arms hang down in the rest pose (not SMPL's T-pose)
    return f"""JOINT {side}Shoulder
      {{ OFFSET {sx * 4} 20 0
        {ROT_ZXY}
        JOINT {side}Arm
        {{ OFFSET {sx * 12} 0 0
          {ROT_ZXY}
          JOINT {side}ForeArm
          {{ OFFSET 0 -28 0
            {ROT_ZXY}
            JOINT {side}Hand
            {{ OFFSET 0 -25 0
              {ROT_ZXY}
              End Site
              {{ OFFSET 0 -8 0 }}
            }}
          }}
        }}
      }}"""


def tiny_bvh(frames: list[list[float]] | None = None, scale: float = 1.0) -> str:
    """A CMU-daz-named skeleton in cm, facing +z, arms down; 2 frames by default."""
    body = f"""HIERARCHY
ROOT Hips
{{ OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  {_leg('Left', 1)}
  {_leg('Right', -1)}
  JOINT LowerBack
  {{ OFFSET 0 10 0
    {ROT_ZXY}
    JOINT Spine
    {{ OFFSET 0 12 0
      {ROT_ZXY}
      JOINT Spine1
      {{ OFFSET 0 12 0
        {ROT_ZXY}
        JOINT Neck
        {{ OFFSET 0 22 0
          {ROT_ZXY}
          JOINT Head
          {{ OFFSET 0 10 0
            {ROT_ZXY}
            End Site
            {{ OFFSET 0 15 0 }}
          }}
        }}
        {_arm('Left', 1)}
        {_arm('Right', -1)}
      }}
    }}
  }}
}}
"""
    nch = 6 + 3 * 21
    if frames is None:
        frames = [[0.0] * nch, [0.0] * nch]
        frames[0][1] = frames[1][1] = 96.0
    for f in frames:
        f[:3] = [v * scale for v in f[:3]]
    if scale != 1.0:
        body = re.sub(r"OFFSET ([-\d. ]+)", lambda m: "OFFSET " + " ".join(
            f"{float(v) * scale:g}" for v in m.group(1).split()), body)
    rows = "\n".join(" ".join(f"{v:g}" for v in f) for f in frames)
    return body + f"MOTION\nFrames: {len(frames)}\nFrame Time: 0.0333333\n{rows}\n"


def _world_bvh_positions(path):
    d = _parse(path)
    pos, _ = bvh_fk(d)
    return d.names, np.einsum("ij,tkj->tki", _R_YUP_TO_ZUP, pos)


def test_tiny_bvh_reproduces_positions_and_rest_pose(tmp_path):
    rng = np.random.default_rng(0)
    frames = [list(np.concatenate(([1.0, 96.0, 3.0], rng.normal(scale=20, size=66)))) for _ in range(4)]
    p = tmp_path / "tiny.bvh"
    p.write_text(tiny_bvh([list(f) for f in frames]))
    m = load_bvh(p, target_fps=None)
    assert m.num_frames == 4 and m.source_fps == pytest.approx(30.0, rel=1e-4)
    names, bw = _world_bvh_positions(p)
    pos, _ = motion_fk(m)
    idx = {n: i for i, n in enumerate(names)}
    floor = np.array([0.0, 0.0, m.source_skeleton.floor_offset_m])  # the floor under the feet is put at z = 0
    for k, n in [(0, "Hips"), (1, "LeftUpLeg"), (4, "LeftLeg"), (7, "LeftFoot"), (10, "LeftToeBase"),
                 (5, "RightLeg"), (9, "Spine1"), (18, "LeftForeArm"), (21, "RightHand"), (15, "Head")]:
        np.testing.assert_allclose(pos[:, k], bw[:, idx[n]] * 0.01 - floor, atol=1e-9, err_msg=n)
    # Rest skeleton: a T-pose (arms out along ±x) with the BVH bone lengths.
    r = m.rest_joints_smpl
    assert r[20, 0] - r[16, 0] == pytest.approx(0.53, abs=1e-9) and abs(r[20, 1] - r[16, 1]) < 0.03
    assert np.linalg.norm(r[4] - r[1]) == pytest.approx(0.42, abs=1e-9)


def test_rest_pose_difference_is_absorbed(tmp_path):
    """All-zero BVH frames (arms hanging) must become SMPL shoulders rotated down from the T-pose."""
    p = tmp_path / "rest.bvh"
    p.write_text(tiny_bvh())
    m = load_bvh(p, target_fps=None)
    aa = m.pose_body_aa[0]
    _, quat = motion_fk(m)  # upper-arm orientation relative to the pelvis (collar + shoulder rotations)
    down_l = quat_rotate_inverse(quat[0, 0], quat_rotate(quat[0, 16], np.array([1.0, 0.0, 0.0])))
    down_r = quat_rotate_inverse(quat[0, 0], quat_rotate(quat[0, 17], np.array([-1.0, 0.0, 0.0])))
    np.testing.assert_allclose(down_l, [0, -1, 0], atol=0.05)
    np.testing.assert_allclose(down_r, [0, -1, 0], atol=0.05)
    for j in (4, 5, 18, 19):  # knees and elbows straight
        assert np.linalg.norm(aa[j - 1]) < 1e-6
    # The body stands upright: its SMPL up axis is world +z, left of the body is world +x (BVH +x).
    r0 = rotvec_to_mat(m.root_orient_aa[0])
    np.testing.assert_allclose(r0 @ [0, 1, 0], [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(r0 @ [1, 0, 0], [1, 0, 0], atol=1e-9)
    # The same pose on the built-in skeleton: hands below the shoulders.
    pos, _ = human_fk(m.root_orient_aa, m.pose_body_aa, m.trans_w, builtin_skeleton())
    assert pos[0, 20, 2] < pos[0, 16, 2] - 0.4


def test_units_and_channel_order(tmp_path):
    nch = 6 + 3 * 21
    f = [0.0] * nch
    f[1] = 96.0
    f[6] = -40.0  # LeftUpLeg Xrotation (first of X Y Z): hip flexion, the knee swings forward (+z BVH)
    f[7] = 10.0
    cm, m_ = tmp_path / "cm.bvh", tmp_path / "m.bvh"
    cm.write_text(tiny_bvh([list(f), list(f)]))
    m_.write_text(tiny_bvh([list(f), list(f)], scale=0.01))
    a, b = load_bvh(cm, target_fps=None), load_bvh(m_, target_fps=None)
    np.testing.assert_allclose(a.trans_w, b.trans_w, atol=1e-9)
    np.testing.assert_allclose(a.pose_body_aa, b.pose_body_aa, atol=1e-9)
    pos, _ = motion_fk(a)
    fwd = -1.0  # BVH +z (facing) is world -y after Y-up -> Z-up
    assert (pos[0, 4, 1] - pos[0, 1, 1]) * fwd > 0.2  # left knee ahead of the hip
    # Rx·Ry order: compare with the matrix product directly.
    d = _parse(cm)
    _, rot = bvh_fk(d)
    rx, ry = np.deg2rad(-40.0), np.deg2rad(10.0)
    mx = np.array([[1, 0, 0], [0, np.cos(rx), -np.sin(rx)], [0, np.sin(rx), np.cos(rx)]])
    my = np.array([[np.cos(ry), 0, np.sin(ry)], [0, 1, 0], [-np.sin(ry), 0, np.cos(ry)]])
    np.testing.assert_allclose(rot[0, d.names.index("LeftUpLeg")], mx @ my, atol=1e-12)


@pytest.mark.parametrize("mutate, match", [
    (lambda s: s.replace("Frames: 2", "Frames: 5"), "truncated MOTION"),
    (lambda s: s.replace("Frames: 2", "Frames: -5"), "'Frames' = -5"),
    (lambda s: s.rstrip("\n") + " 1.0\n", "frame 1 has 70 values"),
    (lambda s: s.rstrip("\n")[:-1] + "x\n", "non-numeric"),
    (lambda s: s.replace("Frames: 2", "Frames: 1").rsplit("\n", 2)[0] + "\n", "at least 2"),
    (lambda s: s.replace("Frame Time: 0.0333333", "Frame Time: 0"), "Frame Time"),
    (lambda s: s.replace("Xposition", "Wposition", 1), "unknown channel"),
    (lambda s: s.split("MOTION")[0], "no MOTION"),
    (lambda s: s.replace("HIERARCHY", "HIERARCHX"), "HIERARCHY"),
    (lambda s: s.rstrip("\n")[:-1] + "nan\n", "non-finite"),
])
def test_bad_bvh(tmp_path, mutate, match):
    p = tmp_path / "bad.bvh"
    p.write_text(mutate(tiny_bvh()))
    with pytest.raises(InvalidMotion, match=match) as ei:
        load_bvh(p)
    assert "bad.bvh" in str(ei.value)


@pytest.mark.parametrize("stem", ["cmu_131_01_start_walk_stop", "cmu_131_03_start_hop_stop"])
def test_cmu_clips_plausible(shared_dir, stem):
    path = shared_dir / "motions" / "cmu_bvh" / f"{stem}.bvh"
    m = load_bvh(path)
    assert m.fps == pytest.approx(50.0) and m.source_fps == pytest.approx(120.0, rel=1e-3)
    for sk in (None, builtin_skeleton()):
        pos, quat = motion_fk(m) if sk is None else human_fk(m.root_orient_aa, m.pose_body_aa, m.trans_w, sk)
        feet = pos[:, [7, 8, 10, 11], 2]
        assert -0.03 < feet.min() < 0.08  # feet reach the ground
        assert 0.85 < np.median(pos[:, 0, 2]) < 1.05  # pelvis height
        # Left is left: in the pelvis frame +x is the body's left.
        for lj, rj in ((1, 2), (16, 17), (7, 8)):
            rel = quat_rotate_inverse(quat[:, 0], pos[:, lj] - pos[:, rj])
            assert (rel[:, 0] > 0).mean() > 0.95
    pos, quat = motion_fk(m)
    disp = pos[-1, 0, :2] - pos[0, 0, :2]
    assert np.linalg.norm(disp) > 1.5
    # Facing the travel direction, and left of it in the world (not mirrored).
    fwd_w = np.einsum("tij,j->ti", np.stack([rotvec_to_mat(a) for a in m.root_orient_aa]), [0, 0, 1.0])
    heading = disp / np.linalg.norm(disp)
    assert np.median(fwd_w[:, :2] @ heading) > 0.8
    left_w = np.array([-heading[1], heading[0]])
    assert np.median((pos[:, 1, :2] - pos[:, 2, :2]) @ left_w) > 0.08
    ankles = np.linalg.norm(pos[:, 7, :2] - pos[:, 8, :2], axis=1)
    assert 0.3 < ankles.max() < 1.2  # stride
    info = motion_info(path)
    assert info["format"] == "bvh" and info["frames"] > 900 and info["gender"] is None
