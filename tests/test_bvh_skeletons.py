"""BVH skeletons of every common convention: joint roles, up axis, unit and floor detected with known answers.

Each fixture is one small human skeleton (metres, Y up, facing +z, T-pose) written in code under another
convention's joint names, turned into the file's up axis and length unit, and lifted off the floor by a known
amount; the loader must find the roles, the axis, the unit and the floor, and its SMPL-layout FK must
reproduce the BVH's own FK on every mapped joint.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gbc_mj.errors import InvalidMotion
from gbc_mj.human.fk import motion_fk
from gbc_mj.load.bvh import BvhConfig, _parse, _translating_joints, bvh_fk, load_bvh, read_joint_map
from gbc_mj.load.bvh_frame import UNITS_M, UP_ROTATIONS
from gbc_mj.load.bvh_roles import read_name
from gbc_mj.smpl_joints import BODY_JOINT_NAMES
from gbc_mj.transforms import quat_rotate_inverse

# role, parent role, offset [m] in a Y-up, +z-forward frame; "L"/"R" roles get mirrored x.
_BODY = [
    ("pelvis", None, (0.0, 0.0, 0.0)),
    ("Lhipdummy", "pelvis", (0.0, 0.0, 0.0)),
    ("Lhip", "Lhipdummy", (0.09, -0.08, 0.0)),
    ("Lknee", "Lhip", (0.0, -0.42, 0.0)),
    ("Lankle", "Lknee", (0.0, -0.41, 0.0)),
    ("Ltoe", "Lankle", (0.0, -0.03, 0.12)),
    ("spine1", "pelvis", (0.0, 0.10, 0.0)),
    ("spine2", "spine1", (0.0, 0.12, 0.0)),
    ("chest", "spine2", (0.0, 0.12, 0.0)),
    ("neck", "chest", (0.0, 0.20, 0.0)),
    ("head", "neck", (0.0, 0.10, 0.0)),
    ("Lcollar", "chest", (0.04, 0.17, 0.0)),
    ("Lshoulder", "Lcollar", (0.12, 0.0, 0.0)),
    ("Lelbow", "Lshoulder", (0.28, 0.0, 0.0)),
    ("Lwrist", "Lelbow", (0.25, 0.0, 0.0)),
    ("Lfinger", "Lwrist", (0.08, 0.0, 0.0)),
]
_END = {"Ltoe": (0.0, 0.0, 0.05), "head": (0.0, 0.15, 0.0), "Lfinger": (0.03, 0.0, 0.0)}
PELVIS_Y = 0.96  # the toe joints stand 2 cm above the floor


def _sided(fmt_l: str, fmt_r: str, role: str, side: str) -> str:
    return (fmt_l if side == "L" else fmt_r).format(role)


def _names(conv: str) -> dict[str, str | None]:
    """Role -> joint name in a convention (None: the convention has no such joint)."""

    def both(**kw: tuple[str, str] | str | None) -> dict[str, str | None]:
        out: dict[str, str | None] = {}
        for role, v in kw.items():
            if role in ("pelvis", "spine1", "spine2", "chest", "neck", "head"):
                out[role] = v if isinstance(v, str) or v is None else v[0]
            else:
                for s in ("L", "R"):
                    out[s + role] = None if v is None else (v[0] if s == "L" else v[1])
        return out

    tables = {
        "cmu": both(
            pelvis="Hips",
            hipdummy=("LHipJoint", "RHipJoint"),
            hip=("LeftHip", "RightHip"),
            knee=("LeftKnee", "RightKnee"),
            ankle=("LeftAnkle", "RightAnkle"),
            toe=("LeftToe", "RightToe"),
            spine1="lowerback",
            spine2="Chest",
            chest="Chest2",
            neck="Neck",
            head="Head",
            collar=("LeftCollar", "RightCollar"),
            shoulder=("LeftShoulder", "RightShoulder"),
            elbow=("LeftElbow", "RightElbow"),
            wrist=("LeftWrist", "RightWrist"),
            finger=("LFingers", "RFingers"),
        ),
        "asf": both(
            pelvis="root",
            hipdummy=("lhipjoint", "rhipjoint"),
            hip=("lfemur", "rfemur"),
            knee=("ltibia", "rtibia"),
            ankle=("lfoot", "rfoot"),
            toe=("ltoes", "rtoes"),
            spine1="lowerback",
            spine2="upperback",
            chest="thorax",
            neck="lowerneck",
            head="head",
            collar=("lclavicle", "rclavicle"),
            shoulder=("lhumerus", "rhumerus"),
            elbow=("lradius", "rradius"),
            wrist=("lwrist", "rwrist"),
            finger=("lfingers", "rfingers"),
        ),
        "mixamo": both(
            pelvis="mixamorig:Hips",
            hipdummy=None,
            hip=("mixamorig:LeftUpLeg", "mixamorig:RightUpLeg"),
            knee=("mixamorig:LeftLeg", "mixamorig:RightLeg"),
            ankle=("mixamorig:LeftFoot", "mixamorig:RightFoot"),
            toe=("mixamorig:LeftToeBase", "mixamorig:RightToeBase"),
            spine1="mixamorig:Spine",
            spine2="mixamorig:Spine1",
            chest="mixamorig:Spine2",
            neck="mixamorig:Neck",
            head="mixamorig:Head",
            collar=("mixamorig:LeftShoulder", "mixamorig:RightShoulder"),
            shoulder=("mixamorig:LeftArm", "mixamorig:RightArm"),
            elbow=("mixamorig:LeftForeArm", "mixamorig:RightForeArm"),
            wrist=("mixamorig:LeftHand", "mixamorig:RightHand"),
            finger=("mixamorig:LeftHandIndex1", "mixamorig:RightHandIndex1"),
        ),
        "games105": both(
            pelvis="RootJoint",
            hipdummy=None,
            hip=("lHip", "rHip"),
            knee=("lKnee", "rKnee"),
            ankle=("lAnkle", "rAnkle"),
            toe=("lToeJoint", "rToeJoint"),
            spine1="pelvis_lowerback",
            spine2=None,
            chest="lowerback_torso",
            neck=None,
            head="torso_head",
            collar=("lTorso_Clavicle", "rTorso_Clavicle"),
            shoulder=("lShoulder", "rShoulder"),
            elbow=("lElbow", "rElbow"),
            wrist=("lWrist", "rWrist"),
            finger=None,
        ),
        "daz": both(
            pelvis="hip",
            hipdummy=None,
            hip=("lThigh", "rThigh"),
            knee=("lShin", "rShin"),
            ankle=("lFoot", "rFoot"),
            toe=("lToe", "rToe"),
            spine1="abdomen",
            spine2="abdomen2",
            chest="chest",
            neck="neck",
            head="head",
            collar=("lCollar", "rCollar"),
            shoulder=("lShldr", "rShldr"),
            elbow=("lForeArm", "rForeArm"),
            wrist=("lHand", "rHand"),
            finger=("lIndex1", "rIndex1"),
        ),
        "bandai": both(
            pelvis="Hips",
            hipdummy=None,
            hip=("UpperLeg_L", "UpperLeg_R"),
            knee=("LowerLeg_L", "LowerLeg_R"),
            ankle=("Foot_L", "Foot_R"),
            toe=("Toes_L", "Toes_R"),
            spine1="Spine",
            spine2=None,
            chest="Chest",
            neck="Neck",
            head="Head",
            collar=("Shoulder_L", "Shoulder_R"),
            shoulder=("UpperArm_L", "UpperArm_R"),
            elbow=("LowerArm_L", "LowerArm_R"),
            wrist=("Hand_L", "Hand_R"),
            finger=None,
        ),
        "unreal": both(
            pelvis="pelvis",
            hipdummy=None,
            hip=("thigh_l", "thigh_r"),
            knee=("calf_l", "calf_r"),
            ankle=("foot_l", "foot_r"),
            toe=("ball_l", "ball_r"),
            spine1="spine_01",
            spine2="spine_02",
            chest="spine_03",
            neck="neck_01",
            head="head",
            collar=("clavicle_l", "clavicle_r"),
            shoulder=("upperarm_l", "upperarm_r"),
            elbow=("lowerarm_l", "lowerarm_r"),
            wrist=("hand_l", "hand_r"),
            finger=("index_01_l", "index_01_r"),
        ),
    }
    tables["biped"] = both(  # 3ds Max Biped: names with spaces
        pelvis="Bip01 Pelvis",
        hipdummy=None,
        hip=("Bip01 L Thigh", "Bip01 R Thigh"),
        knee=("Bip01 L Calf", "Bip01 R Calf"),
        ankle=("Bip01 L Foot", "Bip01 R Foot"),
        toe=("Bip01 L Toe0", "Bip01 R Toe0"),
        spine1="Bip01 Spine",
        spine2="Bip01 Spine1",
        chest="Bip01 Spine2",
        neck="Bip01 Neck",
        head="Bip01 Head",
        collar=("Bip01 L Clavicle", "Bip01 R Clavicle"),
        shoulder=("Bip01 L UpperArm", "Bip01 R UpperArm"),
        elbow=("Bip01 L Forearm", "Bip01 R Forearm"),
        wrist=("Bip01 L Hand", "Bip01 R Hand"),
        finger=("Bip01 L Finger0", "Bip01 R Finger0"),
    )
    tables["unity"] = both(  # Unity humanoid avatar
        pelvis="Hips",
        hipdummy=None,
        hip=("LeftUpperLeg", "RightUpperLeg"),
        knee=("LeftLowerLeg", "RightLowerLeg"),
        ankle=("LeftFoot", "RightFoot"),
        toe=("LeftToes", "RightToes"),
        spine1="Spine",
        spine2="Chest",
        chest="UpperChest",
        neck="Neck",
        head="Head",
        collar=("LeftShoulder", "RightShoulder"),
        shoulder=("LeftUpperArm", "RightUpperArm"),
        elbow=("LeftLowerArm", "RightLowerArm"),
        wrist=("LeftHand", "RightHand"),
        finger=("LeftIndexProximal", "RightIndexProximal"),
    )
    if conv == "generic":  # no name says anything: the hierarchy and the rest pose must
        roles = [r for r, _, _ in _BODY]
        out = {r: f"j{i}" for i, r in enumerate(roles) if r not in ("Lhipdummy", "Lfinger")}
        out |= {
            "R" + r[1:]: f"k{i}"
            for i, r in enumerate(roles)
            if r.startswith("L") and r not in ("Lhipdummy", "Lfinger")
        }
        return out
    return tables[conv]


# SMPL joint -> role, the answer the loader must find.
_SMPL_ROLE = {
    "Pelvis": "pelvis",
    "L_Hip": "Lhip",
    "R_Hip": "Rhip",
    "L_Knee": "Lknee",
    "R_Knee": "Rknee",
    "L_Ankle": "Lankle",
    "R_Ankle": "Rankle",
    "L_Toe": "Ltoe",
    "R_Toe": "Rtoe",
    "Chest": "chest",
    "Head": "head",
    "L_Thorax": "Lcollar",
    "R_Thorax": "Rcollar",
    "L_Shoulder": "Lshoulder",
    "R_Shoulder": "Rshoulder",
    "L_Elbow": "Lelbow",
    "R_Elbow": "Relbow",
    "L_Wrist": "Lwrist",
    "R_Wrist": "Rwrist",
}


def _frame_rows(channels, pars, to_file, *, unit: float, lift_m: float, frames: int, seed: int) -> np.ndarray:
    """The MOTION rows of :func:`write_skeleton_bvh`: the root moving along x and z at the floor's height, random
    joint rotations from the second frame on, world-position channels of non-root joints NaN (filled later)."""
    rng = np.random.default_rng(seed)
    rows = []
    for t in range(frames):
        root_w = np.array([0.1 * t, PELVIS_Y + lift_m, 0.02 * t])  # Y-up test frame
        root_f = to_file @ root_w / unit
        row = []
        for r, ch in channels:
            for c in ch:
                if c.endswith("position"):
                    if pars[r] is None:
                        row.append(root_f["XYZ".index(c[0])])
                    else:  # world position of that joint: filled after FK (_fill_world_position)
                        row.append(float("nan"))
                elif "hipdummy" in r:  # as in real files: the pelvis -> hip bone does not rotate on its own
                    row.append(0.0)
                else:
                    row.append(float(rng.normal(scale=8.0)) if t else 0.0)
        rows.append(row)
    return np.array(rows)


def _fill_world_position(path, text: list[str], data: np.ndarray, joint: str) -> None:
    """Fill ``joint``'s three position channels in ``data`` (in place) with its world position from the file's
    own FK (an exporter quirk); ``path`` is scratch space for the hierarchy ``text``."""
    text_h = (
        "\n".join(text)
        + "\nMOTION\nFrames: 1\nFrame Time: 0.01\n"
        + " ".join("0" for _ in range(data.shape[1]))
        + "\n"
    )
    path.write_text(text_h)
    d = _parse(path)
    col = 0
    for j in d.joints:
        if j.name == joint:
            break
        col += len(j.channels)
    tmp = data.copy()
    tmp[:, col : col + 3] = 0.0
    d.frames = tmp
    pos, _ = bvh_fk(d, frozenset())
    data[:, col : col + 3] = pos[:, [x.name for x in d.joints].index(joint)]


def write_skeleton_bvh(
    path,
    conv: str,
    *,
    up: str = "y",
    unit: float = 0.01,
    lift_m: float = 0.05,
    frames: int = 6,
    seed: int = 0,
    root_channels: str | None = None,
    world_pos_joint: str | None = None,
) -> dict[str, str]:
    """Write a BVH of the test body; returns role -> joint name actually written.

    Args:
        conv: naming convention (see ``_names``) or "generic".
        up: the file's up axis ("y" or "z", either sign); the file frame is the world turned accordingly.
        unit: metres per file unit.
        lift_m: the floor's height in the file (the body stands on it) [m].
        root_channels: the root's 6-channel order (default Xposition Yposition Zposition Zrotation
            Xrotation Yrotation).
        world_pos_joint: a role whose joint gets 6 channels carrying its world position (an exporter quirk).
    """
    names = _names(conv)
    rot = UP_ROTATIONS[up].T  # world (Y-up test frame turned to Z-up) -> file frame
    to_file = rot @ UP_ROTATIONS["y"]
    joints = []
    for role, parent, off in _BODY:
        for side in ("L", "R") if role.startswith("L") else ("",):
            r = side + role[1:] if side else role
            p = None if parent is None else (side + parent[1:] if parent.startswith("L") and side else parent)
            o = np.array(off) * ([-1, 1, 1] if side == "R" else [1, 1, 1])
            joints.append((r, p, o))
    kept = {r for r, _, _ in joints if names.get(r)}

    def parent_of(p):  # skip roles the convention lacks (e.g. no hip dummy): offsets add up
        while p is not None and p not in kept:
            p = next(pp for rr, pp, _ in joints if rr == p)
        return p

    offs = {r: o for r, _, o in joints}
    pars = {r: p for r, p, _ in joints}

    def chain_offset(r):
        o, p = offs[r].copy(), pars[r]
        while p is not None and p not in kept:
            o = o + offs[p]
            p = pars[p]
        return o

    children = {r: [c for c, p, _ in joints if c in kept and parent_of(p) == r] for r in kept}
    rot_order = "CHANNELS 3 Zrotation Xrotation Yrotation"
    order_root = root_channels or "Xposition Yposition Zposition Zrotation Xrotation Yrotation"
    channels: list[tuple[str, list[str]]] = []

    def emit(r, depth):
        pad = "  " * depth
        o = to_file @ chain_offset(r) / unit if pars[r] is not None else np.zeros(3)
        head = "ROOT" if pars[r] is None else "JOINT"
        if pars[r] is None:
            ch = order_root.split()
        elif r == world_pos_joint:
            ch = ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
        else:
            ch = rot_order.split()[2:]
        channels.append((r, ch))
        lines = [
            f"{pad}{head} {names[r]}",
            f"{pad}{{",
            f"{pad}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}",
            f"{pad}  CHANNELS {len(ch)} {' '.join(ch)}",
        ]
        for c in children[r]:
            lines += emit(c, depth + 1)
        if not children[r]:
            e = to_file @ np.array(_END.get("L" + r[1:] if r[0] in "LR" else r, (0.0, 0.05, 0.0))) / unit
            lines += [
                f"{pad}  End Site",
                f"{pad}  {{",
                f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}",
                f"{pad}  }}",
            ]
        lines.append(f"{pad}}}")
        return lines

    text = ["HIERARCHY", *emit("pelvis", 0)]
    data = _frame_rows(channels, pars, to_file, unit=unit, lift_m=lift_m, frames=frames, seed=seed)
    if world_pos_joint is not None:
        _fill_world_position(path, text, data, names[world_pos_joint])
    body = "\n".join(text) + f"\nMOTION\nFrames: {frames}\nFrame Time: 0.0083333\n"
    body += "\n".join(" ".join(f"{v:.6f}" for v in row) for row in data) + "\n"
    path.write_text(body)
    return {r: names[r] for r in kept}


def _check_fk_matches(path, m, atol=1e-6):
    """SMPL FK of the loaded motion = the BVH's own FK (Z-up, metres, floor removed) on mapped joints."""
    si = m.source_skeleton
    d = _parse(path)
    pos, _ = bvh_fk(d, _translating_joints(d)[0])
    w = np.einsum("ij,tkj->tki", UP_ROTATIONS[si.up_axis], pos * si.unit_scale_m)
    w[..., 2] -= si.floor_offset_m
    j, _ = motion_fk(m)
    for smpl, b in si.mapping:
        k = BODY_JOINT_NAMES.index(smpl)
        np.testing.assert_allclose(j[:, k], w[:, d.names.index(b)], atol=atol, err_msg=f"{smpl} ({b})")


CASES = [  # convention, up, unit, expected skeleton label
    ("cmu", "y", UNITS_M["cmu"], "cmu"),
    ("asf", "z", 0.0254, "asf"),
    ("mixamo", "y", 0.01, "mixamo"),
    ("games105", "y", 1.0, "games105"),
    ("daz", "y", 0.01, "daz"),
    ("bandai", "z", 0.01, "bandai"),
    ("unreal", "z", 0.01, "unreal"),
    ("cmu", "-y", 0.001, "cmu"),
    ("biped", "z", 0.0254, "3dsmax_biped"),
    ("unity", "y", 1.0, None),
    ("generic", "y", 0.01, "generic"),
    ("generic", "z", 1.0, "generic"),
]


@pytest.mark.parametrize("conv, up, unit, label", CASES)
def test_convention_roles_axes_unit_floor(tmp_path, conv, up, unit, label):
    p = tmp_path / f"{conv}_{up.replace('-', 'neg')}.bvh"
    written = write_skeleton_bvh(p, conv, up=up, unit=unit, lift_m=0.05)
    m = load_bvh(p, target_fps=None)
    si = m.source_skeleton
    assert label is None or si.skeleton == label
    assert si.up_axis == up
    assert si.unit_scale_m == pytest.approx(unit, rel=1e-12)
    mapping = dict(si.mapping)
    for smpl, role in _SMPL_ROLE.items():
        if role in written:
            assert mapping.get(smpl) == written[role], smpl
    assert 1.5 < si.height_m < 1.9
    # The floor follows the body: the same file 5 cm lower finds a floor exactly 5 cm lower.
    p0 = tmp_path / "low.bvh"
    write_skeleton_bvh(p0, conv, up=up, unit=unit, lift_m=0.0)
    assert si.floor_offset_m - load_bvh(p0, target_fps=None).source_skeleton.floor_offset_m == pytest.approx(
        0.05, abs=1e-6
    )
    _check_fk_matches(p, m)
    j, _ = motion_fk(m)
    assert (j[:, 15, 2] > j[:, 0, 2]).all()  # upright
    assert abs(j[:, [7, 8, 10, 11], 2].min()) < 0.03  # feet at floor level
    # left is left: the left hip lies on the body's +x (SMPL left) side

    _, q = motion_fk(m)
    rel = quat_rotate_inverse(q[:, 0], j[:, 1] - j[:, 2])
    assert (rel[:, 0] > 0).all()


def test_odd_channel_orders_and_six_channel_joints(tmp_path):
    """A root with interleaved position/rotation channels and a joint carrying its world position."""
    p = tmp_path / "odd.bvh"
    write_skeleton_bvh(
        p,
        "mixamo",
        root_channels="Yrotation Xposition Zrotation Yposition Xrotation Zposition",
        world_pos_joint="chest",
    )
    m = load_bvh(p, target_fps=None)
    assert any("hold world positions" in w for w in m.source_skeleton.warnings)
    _check_fk_matches(p, m)
    d = _parse(p)
    keep, _ = _translating_joints(d)
    assert keep == frozenset()  # the chest's channels are world positions, not local offsets


def test_local_translation_channels_are_kept(tmp_path):
    """6-channel joints whose positions are the local offsets (a common exporter habit) stay translations."""
    p = tmp_path / "local.bvh"
    write_skeleton_bvh(p, "cmu")
    text = p.read_text()
    # give Chest (spine2) 6 channels holding its offset
    d = _parse(p)
    col = 0
    for j in d.joints:
        if j.name == "Chest":
            break
        col += len(j.channels)
    off = d.joints[[x.name for x in d.joints].index("Chest")].offset
    head, motion = text.split("MOTION")
    head = head.replace("JOINT Chest\n    {\n      OFFSET", "JOINT Chest\n    {\n      OFFSET", 1)
    lines = head.split("\n")
    i = next(k for k, ln in enumerate(lines) if ln.strip() == "JOINT Chest")
    lines[i + 3] = lines[i + 3].replace("CHANNELS 3", "CHANNELS 6 Xposition Yposition Zposition")
    rows = motion.strip().split("\n")
    new_rows = rows[:2]
    for r in rows[2:]:
        v = r.split()
        v[col:col] = [f"{x:.6f}" for x in off]
        new_rows.append(" ".join(v))
    p.write_text("\n".join(lines) + "MOTION\n" + "\n".join(new_rows) + "\n")
    d = _parse(p)
    keep, notes = _translating_joints(d)
    assert keep == frozenset({[x.name for x in d.joints].index("Chest")}) and not notes
    _check_fk_matches(p, load_bvh(p, target_fps=None))


def test_overrides_up_scale_map(tmp_path):
    p = tmp_path / "cmu.bvh"
    write_skeleton_bvh(p, "cmu", unit=0.01)
    m = load_bvh(p, target_fps=None, cfg=BvhConfig(scale=0.02, up="y"))
    assert m.source_skeleton.unit_scale_m == 0.02 and m.source_skeleton.height_m > 3.0
    mp = tmp_path / "map.toml"
    mp.write_text('Neck = "Neck"\n')
    assert read_joint_map(mp) == {"Neck": "Neck"}
    m = load_bvh(p, target_fps=None, cfg=BvhConfig(map=read_joint_map(mp)))
    assert dict(m.source_skeleton.mapping)["Neck"] == "Neck"
    mp.write_text('Neck = "NoSuchJoint"\n')
    with pytest.raises(InvalidMotion, match="NoSuchJoint") as ei:
        load_bvh(p, cfg=BvhConfig(map=read_joint_map(mp)))
    assert str(ei.value).count(str(p)) == 1


def test_unmappable_skeleton_names_roles_and_way_out(tmp_path):
    p = tmp_path / "snake.bvh"
    chain = "".join(
        f"JOINT s{i}\n{{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(5)
    )
    text = (
        "HIERARCHY\nROOT base\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
        "Yrotation\n"
        + chain
        + "End Site\n{\nOFFSET 0 5 0\n}\n"
        + "}\n" * 6
        + "MOTION\nFrames: 2\nFrame Time: 0.01\n"
        + "\n".join(" ".join(["0"] * 21) for _ in range(2))
        + "\n"
    )
    p.write_text(text)
    with pytest.raises(InvalidMotion) as ei:
        load_bvh(p)
    msg = str(ei.value)
    assert "L_Hip" in msg and "--bvh-map" in msg and msg.count(str(p)) == 1


def test_unit_out_of_range_is_refused(tmp_path):
    p = tmp_path / "tiny_body.bvh"
    write_skeleton_bvh(p, "cmu", unit=0.2)  # 0.2 m per unit: 1.7 m is 8.5 units; no usual unit fits
    with pytest.raises(InvalidMotion, match="--bvh-scale"):
        load_bvh(p)
    m = load_bvh(p, target_fps=None, cfg=BvhConfig(scale=0.2))
    assert 1.5 < m.source_skeleton.height_m < 1.9


def test_motion_decides_up_over_rest_pose(tmp_path):
    """A Y-up rest pose whose root rotation stands the body along Z in every frame is read as Z-up."""
    p = tmp_path / "rot.bvh"
    write_skeleton_bvh(p, "cmu", frames=4)
    head, motion = p.read_text().split("MOTION")
    rows = motion.strip().split("\n")
    out = rows[:2]
    for r in rows[2:]:
        v = [float(x) for x in r.split()]
        x, y, z = v[0], v[1], v[2]
        v[0], v[1], v[2] = x, -z, y  # the root position turned +90° about x
        v[3], v[4], v[5] = 0.0, 90.0, 0.0  # Zrot, Xrot=+90°, Yrot
        out.append(" ".join(f"{a:.6f}" for a in v))
    p.write_text(head + "MOTION\n" + "\n".join(out) + "\n")
    m = load_bvh(p, target_fps=None)
    assert m.source_skeleton.up_axis == "z"
    assert any("rest pose stands along y" in w for w in m.source_skeleton.warnings)
    j, _ = motion_fk(m)
    assert (j[:, 15, 2] > j[:, 0, 2] + 0.3).all()


@pytest.mark.parametrize(
    "name, side, role",
    [
        ("LHipJoint", "L", "hipdummy"),
        ("LeftHip", "L", "thigh"),
        ("lfemur", "L", "thigh"),
        ("rtibia", "R", "knee"),
        ("mixamorig:LeftUpLeg", "L", "thigh"),
        ("mixamorig:LeftLeg", "L", "knee"),
        ("lHip", "L", "thigh"),
        ("UpperLeg_L", "L", "thigh"),
        ("LowerLeg_R", "R", "knee"),
        ("thigh_l", "L", "thigh"),
        ("calf_r", "R", "knee"),
        ("Bip01_L_Thigh", "L", "thigh"),
        ("lShldrBend", "L", "upperarm"),
        ("lThighTwist", "L", "extra"),
        ("LeftHandIndex1", "L", "extra"),
        ("RightHandEnd", "R", "extra"),
        ("LeftShoulder", "L", "shoulder"),
        ("lTorso_Clavicle", "L", "clavicle"),
        ("torso_head", None, "head"),
        ("Hips", None, "pelvis"),
        ("hip", None, "pelvis"),
        ("LeftForeArm", "L", "elbow"),
        ("lhand", "L", "wrist"),
        ("RThumb", "R", "extra"),
        ("LeftToeBase", "L", "toe"),
        ("ball_l", "L", "toe"),
        ("Spine3", None, "spine"),
        ("lowerneck", None, "neck"),
    ],
)
def test_read_name(name, side, role):
    r = read_name(name)
    assert (r.side, r.role) == (side, role)


@pytest.mark.parametrize(
    "stem",
    [
        "cmu131_02_start_walk_stop",
        "cmu01_01_forward_jumps_turn",
        "cmu14_14_jacks_jog_squats",
        "cmu_jumping_jacks_30fps",
        "fair_walking",
        "fair_running",
        "fair_jumping_in_place",
        "fair_skipping",
        "asf_walk_circle",
        "asf_karate_front_kick",
        "g105_walk_straight",
        "g105_walk_turn_left",
        "g105_idle",
        "pymo_walk_figure8_AV_8Walk_Meredith",
        "mocapbank_stand_crouch",
    ],
)
def test_shared_real_clips_upright_plausible_grounded(shared_dir, stem):
    path = shared_dir / "motions" / "real" / f"{stem}.bvh"
    if not path.exists():
        pytest.skip(f"{path} not present")
    m = load_bvh(path, target_fps=None)
    si = m.source_skeleton
    j, _ = motion_fk(m)
    assert (j[:, 15, 2] > j[:, 0, 2]).mean() >= 0.99
    assert 1.4 <= si.height_m <= 2.0
    assert abs(j[:, [7, 8, 10, 11], 2].min()) <= 0.03
    assert not math.isnan(si.floor_offset_m)
    _check_fk_matches(path, m, atol=0.08)  # CMU's two-joint neck is one SMPL joint: head within 8 cm


def test_feet_unit_and_mirrored_names_warning(tmp_path):
    """A skeleton in feet is read as feet; left/right names that contradict the toes are reported."""
    p = tmp_path / "ft.bvh"
    write_skeleton_bvh(p, "mixamo", unit=0.3048)
    m = load_bvh(p, target_fps=None)
    assert m.source_skeleton.unit_scale_m == 0.3048 and 1.4 < m.source_skeleton.height_m < 2.0
    assert not any("swapped" in w for w in m.source_skeleton.warnings)
    text = p.read_text().replace("Left", "Tmp").replace("Right", "Left").replace("Tmp", "Right")
    q = tmp_path / "mirrored.bvh"
    q.write_text(text)
    assert any("swapped" in w for w in load_bvh(q, target_fps=None).source_skeleton.warnings)
