"""compile_robot: inline biped fixtures (analytic oracles), bad input, cache, mirror rules, shared/built-in robots."""

from __future__ import annotations

import json
import struct
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from _contract import CONTRACT_INFO_KEYS

from gbc_mj.errors import CompileError
from gbc_mj.robot import compile as compile_mod
from gbc_mj.robot.compile import compile_robot, write_mjcf
from gbc_mj.robot.model import mirror_name
from gbc_mj.robot.registry import get_robot, list_robots, resolve_robot
from gbc_mj.robot.spec import FootSpec, MappingEntry, RobotSpec

THIGH, SHIN, SOLE_H, ANKLE_DROP = 0.30, 0.28, 0.04, 0.03  # [m] of the fixture biped


def _inertial(mass: float = 1.0) -> str:
    return (
        f'<inertial><mass value="{mass}"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" '
        'iyz="0"/></inertial>'
    )


def biped_urdf(*, extra: str = "", sole_mesh: str | None = None, foot_inertial: bool = True) -> str:
    """Pelvis + waist yaw torso + two legs (hip roll, hip pitch, knee, ankle roll) with box soles."""
    legs = []
    for side, y in (("left", 0.1), ("right", -0.1)):
        sole = f'<mesh filename="{sole_mesh}"/>' if sole_mesh else f'<box size="0.2 0.08 {SOLE_H}"/>'
        legs.append(f"""
  <link name="{side}_hip_link">{_inertial(0.5)}</link>
  <link name="{side}_thigh_link">{_inertial()}<collision><origin xyz="0 0 -0.15"/>
    <geometry><cylinder radius="0.04" length="0.2"/></geometry></collision></link>
  <link name="{side}_shin_link">{_inertial()}</link>
  <link name="{side}_foot_link">{_inertial(0.3) if foot_inertial else ""}
    <collision name="{side}_sole"><origin xyz="0.03 0 {-ANKLE_DROP}"/><geometry>{sole}</geometry></collision>
    <visual><geometry><mesh filename="package://nowhere/meshes/{side}_foot.stl"/></geometry></visual></link>
  <link name="{side}_toe_link"/>
  <joint name="{side}_hip_roll_joint" type="revolute"><parent link="pelvis"/><child link="{side}_hip_link"/>
    <origin xyz="0 {y} -0.05"/><axis xyz="1 0 0"/><limit lower="-0.5" upper="0.6" effort="80" velocity="20"/></joint>
  <joint name="{side}_hip_pitch_joint" type="revolute"><parent link="{side}_hip_link"/>
    <child link="{side}_thigh_link"/><axis xyz="0 1 0"/><limit lower="-2" upper="1.5" effort="90" velocity="21"/>
  </joint>
  <joint name="{side}_knee_joint" type="revolute"><parent link="{side}_thigh_link"/><child link="{side}_shin_link"/>
    <origin xyz="0 0 -{THIGH}"/><axis xyz="0 1 0"/><limit lower="0" upper="2.4" effort="120" velocity="14"/></joint>
  <joint name="{side}_ankle_roll_joint" type="revolute"><parent link="{side}_shin_link"/>
    <child link="{side}_foot_link"/><origin xyz="0 0 -{SHIN}"/><axis xyz="1 0 0"/>
    <limit lower="-0.3" upper="0.3" effort="40" velocity="9"/></joint>
  <joint name="{side}_toe_joint" type="fixed"><parent link="{side}_foot_link"/><child link="{side}_toe_link"/>
    <origin xyz="0.12 0 -0.05"/></joint>""")
    return f"""<?xml version="1.0"?>
<robot name="biped">
  <mujoco><compiler meshdir="meshes" discardvisual="false"/></mujoco>
  <link name="pelvis">{_inertial(3.0)}<collision><geometry><box size="0.15 0.25 0.1"/></geometry></collision></link>
  <link name="torso_link">{_inertial(5.0)}<collision><origin xyz="0 0 0.2"/><geometry><box size="0.15 0.25 0.3"/>
    </geometry></collision></link>
  <joint name="waist_yaw_joint" type="revolute"><parent link="pelvis"/><child link="torso_link"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="50" velocity="10"/></joint>
  {"".join(legs)}
  {extra}
</robot>"""


def biped_spec(path: Path, **kw: object) -> RobotSpec:
    base = dict(
        name="biped",
        source=path,
        root_body="pelvis",
        feet=(
            FootSpec("left_foot", "left_foot_link", ("left_sole",), (0.03, 0.0, -0.05)),
            FootSpec("right_foot", "right_foot_link", ("right_sole",), (0.03, 0.0, -0.05)),
        ),
        mapping=(
            MappingEntry("Pelvis", "pelvis"),
            MappingEntry("L_Knee", "left_shin_link"),
            MappingEntry("R_Knee", "right_shin_link", weight=2.0),
            MappingEntry("L_Ankle", "left_foot_link", offset=(0.0, 0.0, -0.03)),
        ),
    )
    base.update(kw)
    return RobotSpec(**base)  # type: ignore[arg-type]


@pytest.fixture()
def cache(tmp_path: Path) -> Path:
    return tmp_path / "cache"


@pytest.fixture()
def biped(tmp_path: Path) -> Path:
    p = tmp_path / "biped" / "biped.urdf"
    p.parent.mkdir()
    p.write_text(biped_urdf())
    return p


def _foot_contacts(robot: object, qpos: np.ndarray) -> list[int]:
    m = robot.model  # type: ignore[attr-defined]
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    mujoco.mj_collision(m, d)
    counts = []
    for gids in robot.foot_geom_ids:  # type: ignore[attr-defined]
        c = d.contact[: d.ncon]
        hit = [
            (c.geom1[i] == robot.floor_geom_id and c.geom2[i] in gids)  # type: ignore[attr-defined]
            or (c.geom2[i] == robot.floor_geom_id and c.geom1[i] in gids)
            for i in range(d.ncon)
        ]
        counts.append(int(sum(hit)))
    return counts


def _min_foot_dist(robot: object, qpos: np.ndarray) -> float:
    m = robot.model  # type: ignore[attr-defined]
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    ft = np.zeros(6)
    return min(
        mujoco.mj_geomDistance(m, d, robot.floor_geom_id, g, 10.0, ft)  # type: ignore[attr-defined]
        for gs in robot.foot_geom_ids
        for g in gs
    )  # type: ignore[attr-defined]


def assert_stands(robot: object) -> None:
    """Lowest foot geometry on the floor within 1 mm at the default pose; >= 3 floor contacts per foot."""
    assert abs(_min_foot_dist(robot, robot.default_qpos)) <= 1e-3  # type: ignore[attr-defined]
    assert min(_foot_contacts(robot, robot.default_qpos)) >= 3  # type: ignore[attr-defined]


def assert_mirror_fk(robot: object, rng: np.random.Generator, n: int = 5, atol: float = 1e-9) -> None:
    """Oracle: FK of the mirrored joint vector = reflection M of FK of the original, body by partner body.

    Only bodies on a joint are compared: fixed sensor frames (lidar, camera) sit off the centre line.
    """
    m = robot.model  # type: ignore[attr-defined]
    names = [m.body(b).name for b in range(m.nbody)]
    moving = np.flatnonzero(m.body_jntnum > 0)
    partner = np.array([names.index(mirror_name(nm, names)) for nm in names])
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]  # type: ignore[attr-defined]
    d = mujoco.MjData(m)
    for _ in range(n):
        q = rng.uniform(lo, hi) * 0.3
        pos = []
        for jp in (q, robot.mirror.apply(q)):  # type: ignore[attr-defined]
            d.qpos[:] = robot.qpos_from(np.zeros(3), np.array([1.0, 0, 0, 0]), jp)  # type: ignore[attr-defined]
            mujoco.mj_kinematics(m, d)
            pos.append(d.xpos.copy())
        reflected = pos[0] * np.array([1.0, -1.0, 1.0])
        np.testing.assert_allclose(
            pos[1][partner[moving]], reflected[moving], atol=atol, err_msg=str([names[b] for b in moving])
        )


# ----------------------------------------------------------------------------------------------- inline biped
def test_biped_compiles_with_contract_elements(biped: Path, cache: Path) -> None:
    r = compile_robot(biped_spec(biped), cache_dir=cache)
    m = r.model
    assert m.nq == 7 + 9 and m.nv == 6 + 9
    assert (
        m.joint("root").type == mujoco.mjtJoint.mjJNT_FREE
        and m.jnt_bodyid[m.joint("root").id] == r.root_body_id
    )
    assert m.geom("floor").type == mujoco.mjtGeom.mjGEOM_PLANE
    assert [m.site(i).name for i in r.foot_site_ids] == ["left_foot_site", "right_foot_site"]
    assert r.dof_names[0] == "waist_yaw_joint" and len(r.dof_names) == 9
    np.testing.assert_array_equal(r.qpos_adr, [m.joint(n).qposadr[0] for n in r.dof_names])
    i = r.dof_names.index("left_knee_joint")
    assert tuple(r.joint_limits[i]) == (0.0, 2.4)
    assert r.velocity_limits[i] == 14.0 and r.effort_limits[i] == 120.0
    np.testing.assert_allclose(m.jnt_actfrcrange[m.joint("left_knee_joint").id], [-120, 120])
    assert r.mass_kg == pytest.approx(
        3 + 5 + 2 * (0.5 + 1 + 1 + 0.3) + 2 * 1e-3, rel=1e-12
    )  # toes: repaired 1 g
    np.testing.assert_array_equal(r.mapping_human_idx, [0, 4, 5, 7])
    np.testing.assert_allclose(r.mapping_weights, [1, 1, 2, 1])
    np.testing.assert_allclose(r.mapping_offsets[3], [0, 0, -0.03])
    info = r.info_json()
    assert CONTRACT_INFO_KEYS <= set(info)
    json.dumps(info, allow_nan=False)
    assert info["joint_limits"]["left_knee_joint"] == [0.0, 2.4]


def test_standing_height_analytic(biped: Path, cache: Path) -> None:
    r = compile_robot(biped_spec(biped), cache_dir=cache)
    # Root at z: hips 0.05 below, thigh + shin, ankle drop, half sole.
    expected = 0.05 + THIGH + SHIN + ANKLE_DROP + SOLE_H / 2
    assert r.standing_root_height_m == pytest.approx(expected, abs=1e-9)
    assert r.default_qpos[2] == pytest.approx(expected)
    assert_stands(r)
    assert _foot_contacts(r, r.default_qpos) == [4, 4]  # box on plane


def test_standing_height_with_default_pose(biped: Path, cache: Path) -> None:
    a = 0.4
    pose = {
        "left_hip_pitch_joint": -a,
        "left_knee_joint": 2 * a,
        "right_hip_pitch_joint": -a,
        "right_knee_joint": 2 * a,
    }
    r = compile_robot(biped_spec(biped, default_pose=pose), cache_dir=cache)
    # Knee at -(THIGH cos a), ankle below it by SHIN cos a; the foot pitches by -a + 2a = a, so the sole
    # box corner drops further: lowest corner of a box (0.2 x 0.04) centred 0.03 forward, ANKLE_DROP down.
    ankle_z = -0.05 - (THIGH + SHIN) * np.cos(a)
    corners = np.array([[0.03 + sx * 0.1, -ANKLE_DROP + sz * SOLE_H / 2] for sx in (-1, 1) for sz in (-1, 1)])
    c, s = np.cos(a), np.sin(a)  # rotation about +y by a: z' = -x s + z c
    lowest = min(-x * s + z * c for x, z in corners)
    assert r.standing_root_height_m == pytest.approx(-(ankle_z + lowest), abs=1e-9)
    np.testing.assert_allclose(r.default_joint_pos[r.dof_names.index("left_knee_joint")], 2 * a)
    assert abs(_min_foot_dist(r, r.default_qpos)) < 1e-9


def test_written_mjcf_is_standalone_and_matches(biped: Path, cache: Path, tmp_path: Path) -> None:
    r = compile_robot(biped_spec(biped), cache_dir=cache)
    out = write_mjcf(r, tmp_path / "out")
    assert out.name == "biped.xml"
    m2 = mujoco.MjModel.from_xml_path(str(out))
    assert (m2.nq, m2.nbody, m2.ngeom) == (r.model.nq, r.model.nbody, r.model.ngeom)
    assert [m2.geom(i).name for i in range(m2.ngeom)] == [r.model.geom(i).name for i in range(r.model.ngeom)]
    np.testing.assert_allclose(m2.key("stand").qpos, r.default_qpos)
    np.testing.assert_allclose(m2.jnt_range, r.model.jnt_range)


def test_cache_hit_skips_the_build(biped: Path, cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    r1 = compile_robot(biped_spec(biped), cache_dir=cache)

    def boom(*a: object, **k: object) -> None:
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(compile_mod, "_build", boom)
    r2 = compile_robot(biped_spec(biped), cache_dir=cache)
    assert r2.model_hash == r1.model_hash and r2.mjcf_path == r1.mjcf_path
    np.testing.assert_array_equal(r2.default_qpos, r1.default_qpos)
    assert r2.foot_geom_ids == r1.foot_geom_ids and r2.mirror.pairs == r1.mirror.pairs
    with pytest.raises(AssertionError, match="rebuilt"):  # a changed config is a different entry
        compile_robot(biped_spec(biped, default_pose={"left_knee_joint": 0.1}), cache_dir=cache)


def test_cache_env_and_damaged_entry(biped: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GBC_MJ_CACHE", str(tmp_path / "envcache"))
    r = compile_robot(biped_spec(biped))
    assert r.mjcf_path.parent.parent == tmp_path / "envcache"
    (r.mjcf_path.parent / "meta.json").write_text("{not json")
    r2 = compile_robot(biped_spec(biped))
    assert r2.model_hash == r.model_hash and json.loads((r.mjcf_path.parent / "meta.json").read_text())


def test_mirror_rules_biped(biped: Path, cache: Path, rng: np.random.Generator) -> None:
    r = compile_robot(biped_spec(biped), cache_dir=cache)
    sign = dict(zip(r.dof_names, r.mirror.sign, strict=True))
    assert sign["waist_yaw_joint"] == -1 and sign["left_hip_roll_joint"] == -1
    assert sign["left_hip_pitch_joint"] == 1 and sign["left_knee_joint"] == 1
    np.testing.assert_array_equal(r.mirror.perm[r.mirror.perm], np.arange(9))
    np.testing.assert_array_equal(r.mirror.foot_perm, [1, 0])
    q = rng.normal(size=9)
    np.testing.assert_allclose(r.mirror.apply(r.mirror.apply(q)), q)
    assert_mirror_fk(r, rng)
    r2 = compile_robot(
        biped_spec(
            biped,
            mirror_signs={"waist_yaw_joint": 1},
            mirror_pairs=(
                ("left_knee_joint", "right_hip_pitch_joint"),
                ("left_hip_pitch_joint", "right_knee_joint"),
            ),
        ),
        cache_dir=cache,
    )
    s2 = dict(zip(r2.dof_names, r2.mirror.sign, strict=True))
    assert s2["waist_yaw_joint"] == 1
    assert r2.dof_names[r2.mirror.perm[r2.dof_names.index("left_knee_joint")]] == "right_hip_pitch_joint"


def test_qpos_from(biped: Path, cache: Path, rng: np.random.Generator) -> None:
    r = compile_robot(biped_spec(biped), cache_dir=cache)
    t = 4
    pos, quat, jp = rng.normal(size=(t, 3)), np.tile([1.0, 0, 0, 0], (t, 1)), rng.normal(size=(t, 9))
    q = r.qpos_from(pos, quat, jp)
    assert q.shape == (t, r.model.nq)
    np.testing.assert_array_equal(q[:, :3], pos)
    np.testing.assert_array_equal(q[:, r.qpos_adr], jp)
    with pytest.raises(ValueError, match="expected"):
        r.qpos_from(pos, quat, jp[:, :3])


def test_fusestatic_keeps_configured_fixed_links(biped: Path, cache: Path) -> None:
    fused = compile_robot(biped_spec(biped), cache_dir=cache)
    assert mujoco.mj_name2id(fused.model, mujoco.mjtObj.mjOBJ_BODY, "left_toe_link") < 0
    spec = biped_spec(
        biped, mapping=(MappingEntry("Pelvis", "pelvis"), MappingEntry("L_Toe", "left_toe_link"))
    )
    kept = compile_robot(spec, cache_dir=cache)
    toe = kept.model.body("left_toe_link").id
    assert kept.mapping_body_ids[1] == toe
    np.testing.assert_allclose(kept.model.body_pos[toe], [0.12, 0, -0.05])


def test_inertia_repair_and_derived_feet(tmp_path: Path, cache: Path) -> None:
    p = tmp_path / "b.urdf"
    p.write_text(biped_urdf(foot_inertial=False))
    spec = biped_spec(
        p, feet=(FootSpec("left_foot", "left_foot_link"), FootSpec("right_foot", "right_foot_link"))
    )
    r = compile_robot(spec, cache_dir=cache)
    foot = r.model.body("left_foot_link").id
    assert r.model.body_mass[foot] == pytest.approx(
        2e-3
    )  # foot + fused toe: 1 g each, not a 0.64 kg box of water
    assert [r.model.geom(g).name for g in r.foot_geom_ids[0]] == ["left_sole"]
    # Derived site: centre of the sole in x-y, at its lowest point.
    np.testing.assert_allclose(
        r.model.site_pos[r.foot_site_ids[0]], [0.03, 0, -ANKLE_DROP - SOLE_H / 2], atol=1e-9
    )
    assert_stands(r)


def _write_stl_box(path: Path, size: tuple[float, float, float]) -> None:
    hx, hy, hz = (s / 2 for s in size)
    v = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
    faces = [
        (0, 1, 3),
        (0, 3, 2),
        (4, 6, 7),
        (4, 7, 5),
        (0, 4, 5),
        (0, 5, 1),
        (2, 3, 7),
        (2, 7, 6),
        (0, 2, 6),
        (0, 6, 4),
        (1, 5, 7),
        (1, 7, 3),
    ]
    data = bytearray(b"\0" * 80 + struct.pack("<I", len(faces)))
    for f in faces:
        data += struct.pack("<12fH", 0, 0, 0, *v[f[0]], *v[f[1]], *v[f[2]], 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("uri", ["package://biped_pkg/meshes/sole.stl", "meshes/sole.stl", "sole.stl"])
def test_mesh_paths_resolved(tmp_path: Path, cache: Path, uri: str) -> None:
    pkg = tmp_path / "biped_pkg"
    _write_stl_box(pkg / "meshes" / "sole.stl", (0.2, 0.08, SOLE_H))
    p = pkg / "urdf" / "b.urdf"
    p.parent.mkdir(parents=True)
    # meshdir="meshes" relative to urdf/ does not exist; package:// and strippath-style lookups must still work.
    text = biped_urdf(sole_mesh=uri).replace('meshdir="meshes"', 'meshdir="../meshes"')
    p.write_text(text)
    r = compile_robot(biped_spec(p, packages={"biped_pkg": pkg}), cache_dir=cache)
    g = r.foot_geom_ids[0][0]
    assert r.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
    assert r.standing_root_height_m == pytest.approx(0.05 + THIGH + SHIN + ANKLE_DROP + SOLE_H / 2, abs=1e-6)
    xml = r.mjcf_path.read_text()
    assert str((pkg / "meshes" / "sole.stl").resolve()) in xml  # absolute: the artifact loads anywhere


# ----------------------------------------------------------------------------------------------- bad input
_LIMIT = '<limit lower="0" upper="1" effort="1" velocity="1"/>'
_LOOP = f"""<robot name="x"><link name="a"/><link name="b"/><link name="c"/>
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/>{_LIMIT}</joint>
<joint name="j2" type="revolute"><parent link="b"/><child link="c"/>{_LIMIT}</joint>
<joint name="j3" type="revolute"><parent link="c"/><child link="b"/>{_LIMIT}</joint>
</robot>"""
_BAD_URDF = [
    ("malformed", "<robot name='x'><link name='a'></robot>", r"bad\.urdf: malformed XML"),
    ("two roots", "<robot name='x'><link name='a'/><link name='b'/></robot>", r"several root links \(a, b\)"),
    ("loop", _LOOP, r"joint 'j3': link 'b' already has parent 'a'"),
    (
        "joint type",
        "<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='screw'><parent link='a'/>"
        "<child link='b'/></joint></robot>",
        r"joint 'j': unknown type 'screw'",
    ),
    (
        "missing link",
        "<robot name='x'><link name='a'/><joint name='j' type='fixed'><parent link='a'/>"
        "<child link='zz'/></joint></robot>",
        r"joint 'j': <child link='zz'> names no <link>",
    ),
    ("not urdf", "<mujoco/>", r"root element is <mujoco>"),
]


@pytest.mark.parametrize(("label", "text", "match"), _BAD_URDF, ids=[b[0] for b in _BAD_URDF])
def test_bad_urdf(tmp_path: Path, cache: Path, label: str, text: str, match: str) -> None:
    p = tmp_path / "bad.urdf"
    p.write_text(text)
    with pytest.raises(CompileError, match=match):
        compile_robot(RobotSpec(name="bad", source=p, root_body="a"), cache_dir=cache)
    assert not cache.exists() or not list(cache.rglob("*.xml"))


_BAD_SPEC = [
    (
        "mapping body",
        dict(mapping=(MappingEntry("Pelvis", "pelvis"), MappingEntry("L_Knee", "no_such_link"))),
        r"biped\.urdf: mapping 'L_Knee' names body 'no_such_link'",
    ),
    (
        "foot geom",
        dict(feet=(FootSpec("left_foot", "left_foot_link", ("no_sole",)),)),
        r"foot 'left_foot' geom 'no_sole' does not exist \(geoms of body 'left_foot_link': left_sole\)",
    ),
    ("foot body", dict(feet=(FootSpec("left_foot", "no_body"),)), r"foot 'left_foot' body 'no_body'"),
    ("root body", dict(root_body="left_shin_link"), r"root_body 'left_shin_link' is not the root"),
    ("root missing", dict(root_body="base"), r"root_body 'base' is not a body"),
    ("pose joint", dict(default_pose={"elbow": 1.0}), r"default_pose names joint 'elbow'"),
    ("pose range", dict(default_pose={"left_knee_joint": -1.0}), r"left_knee_joint = -1.0 outside its range"),
    ("exclusion", dict(contact_exclusions=(("pelvis", "nope"),)), r"contact_exclusions names body 'nope'"),
    ("mirror", dict(mirror_pairs=(("left_knee_joint", "nope"),)), r"mirror pair names unknown joint 'nope'"),
    (
        "mirror asym",
        dict(mirror_pairs=(("left_knee_joint", "right_hip_pitch_joint"),)),
        r"mirror pairs are not symmetric for left_hip_pitch_joint, right_knee_joint",
    ),
    ("mirror sign", dict(mirror_signs={"nope": 1}), r"mirror sign names unknown joint 'nope'"),
]


@pytest.mark.parametrize(("label", "changes", "match"), _BAD_SPEC, ids=[b[0] for b in _BAD_SPEC])
def test_bad_spec(biped: Path, cache: Path, label: str, changes: dict, match: str) -> None:
    with pytest.raises(CompileError, match=match):
        compile_robot(biped_spec(biped, **changes), cache_dir=cache)
    assert not cache.exists() or not list(cache.rglob("*.*"))  # nothing half-written


def test_missing_mesh_and_visuals(tmp_path: Path, cache: Path) -> None:
    p = tmp_path / "b.urdf"
    p.write_text(biped_urdf(sole_mesh="package://biped_pkg/meshes/absent.stl"))
    with pytest.raises(
        CompileError,
        match=r"b\.urdf: link 'left_foot_link' collision mesh "
        r"'package://biped_pkg/meshes/absent\.stl' not found",
    ):
        compile_robot(biped_spec(p), cache_dir=cache)
    q = tmp_path / "v.urdf"
    q.write_text(biped_urdf())  # visual meshes are absent: fine unless they are kept
    compile_robot(biped_spec(q), cache_dir=cache)
    with pytest.raises(
        CompileError, match=r"visual mesh 'package://nowhere/meshes/left_foot\.stl' not found"
    ):
        compile_robot(biped_spec(q), keep_visual=True, cache_dir=cache)


def test_world_link_and_floating_joint_stripped(tmp_path: Path, cache: Path) -> None:
    extra = (
        '<link name="world"/><joint name="floating_base_joint" type="floating"><parent link="world"/>'
        '<child link="pelvis"/></joint>'
    )
    p = tmp_path / "w.urdf"
    p.write_text(biped_urdf(extra=extra))
    r = compile_robot(biped_spec(p), cache_dir=cache)
    assert r.model.njnt == 10 and r.model.joint("root").type == mujoco.mjtJoint.mjJNT_FREE


def test_mjcf_input(biped: Path, cache: Path, tmp_path: Path) -> None:
    r = compile_robot(biped_spec(biped), cache_dir=cache)
    text = r.mjcf_path.read_text().replace('name="root"', 'name="base_free"')
    p = tmp_path / "biped_mjcf.xml"
    p.write_text(text)
    r2 = compile_robot(biped_spec(p), cache_dir=cache)
    assert r2.model.joint("root").type == mujoco.mjtJoint.mjJNT_FREE
    assert r2.dof_names == r.dof_names
    assert np.isnan(r2.velocity_limits).all()
    np.testing.assert_allclose(r2.effort_limits, r.effort_limits)  # from the joints' actuatorfrcrange
    assert r2.standing_root_height_m == pytest.approx(r.standing_root_height_m, abs=1e-9)
    bad = tmp_path / "bad.xml"
    bad.write_text(
        '<mujoco><worldbody><body name="pelvis"><geom type="mesh" mesh="nope"/></body></worldbody></mujoco>'
    )
    with pytest.raises(CompileError, match=r"bad\.xml: MJCF does not load|bad\.xml: MuJoCo compile failed"):
        compile_robot(RobotSpec(name="bad", source=bad, root_body="pelvis"), cache_dir=cache)


def test_resolve_robot_derives_biped(biped: Path, cache: Path) -> None:
    spec = resolve_robot(biped)
    assert spec.root_body == "pelvis" and [f.body for f in spec.feet] == ["left_foot_link", "right_foot_link"]
    r = compile_robot(spec, cache_dir=cache)
    assert_stands(r)


# ----------------------------------------------------------------------------------------------- shared robots
H1_FEET = (FootSpec("left_foot", "left_ankle_link"), FootSpec("right_foot", "right_ankle_link"))
G1_FEET = (FootSpec("left_foot", "left_ankle_roll_link"), FootSpec("right_foot", "right_ankle_roll_link"))


def test_shared_h1(shared_dir: Path, cache: Path, rng: np.random.Generator) -> None:
    src = shared_dir / "models/unitree_h1/urdf/h1.urdf"
    spec = RobotSpec(
        name="h1_shared",
        source=src,
        root_body="pelvis",
        feet=H1_FEET,
        mapping=(
            MappingEntry("Pelvis", "pelvis"),
            MappingEntry("L_Knee", "left_knee_link"),
            MappingEntry("R_Knee", "right_knee_link"),
        ),
    )
    r = compile_robot(spec, cache_dir=cache)
    assert len(r.dof_names) == 19 and r.model.nq == 26
    assert r.velocity_limits[r.dof_names.index("left_knee_joint")] == 14.0
    assert r.effort_limits[r.dof_names.index("left_knee_joint")] == 300.0
    assert r.mass_kg == pytest.approx(r.model.body_subtreemass[1])
    assert_stands(r)
    assert_mirror_fk(r, rng)
    sign = dict(zip(r.dof_names, r.mirror.sign, strict=True))
    assert sign["left_shoulder_roll_joint"] == -1 and sign["left_knee_joint"] == 1


def test_shared_g1(shared_dir: Path, cache: Path, rng: np.random.Generator) -> None:
    src = shared_dir / "models/unitree_g1/g1_29dof_rev_1_0.urdf"
    spec = RobotSpec(
        name="g1_shared",
        source=src,
        root_body="pelvis",
        feet=G1_FEET,
        mapping=(MappingEntry("Pelvis", "pelvis"), MappingEntry("Head", "head_link")),
    )
    r = compile_robot(spec, cache_dir=cache)
    assert len(r.dof_names) == 29 and r.model.nq == 36
    assert r.dof_names[:6] == (
        "left_hip_pitch_joint",
        "left_hip_roll_joint",
        "left_hip_yaw_joint",
        "left_knee_joint",
        "left_ankle_pitch_joint",
        "left_ankle_roll_joint",
    )
    assert r.model.body("head_link")  # a fixed link kept because the mapping names it
    assert sum(r.model.geom_type == mujoco.mjtGeom.mjGEOM_MESH) > 0
    assert [len(g) for g in r.foot_geom_ids] == [4, 4]  # the four sole spheres
    assert_stands(r)
    assert _foot_contacts(r, r.default_qpos) == [4, 4]
    assert_mirror_fk(r, rng, atol=1e-4)  # Unitree's shoulder y offsets differ by 1e-5 m left vs right


def test_shared_op3_xacro(shared_dir: Path, cache: Path) -> None:
    src = shared_dir / "models/robotis_op3_xacro/urdf/robotis_op3.urdf.xacro"
    spec = resolve_robot(src)  # op3_description found by its package.xml; feet from l_/r_ank_roll_link
    assert spec.root_body == "body_link" and [f.body for f in spec.feet] == [
        "l_ank_roll_link",
        "r_ank_roll_link",
    ]
    with pytest.raises(
        CompileError,
        match=r"robotis_op3\.urdf\.xacro: link '\w+' collision mesh "
        r"'package://op3_description/meshes/\w+\.stl' not found",
    ):
        compile_robot(spec, cache_dir=cache)


# ----------------------------------------------------------------------------------------------- built-in robots
@pytest.mark.parametrize(("name", "ndof"), [("g1", 29), ("h1", 19)])
def test_builtin_robot_compiles_and_stands(
    name: str, ndof: int, cache: Path, rng: np.random.Generator
) -> None:
    if name not in list_robots():
        pytest.skip(f"models/{name} not written yet")
    # a robot of its own, not the session's g1 / h1: this test compiles cold into ``cache``, then warm
    r = compile_robot(get_robot(name), cache_dir=cache)
    assert len(r.dof_names) == ndof
    assert r.mapping_body_ids.size and r.mapping_human_idx[0] == 0
    assert_stands(r)
    assert_mirror_fk(r, rng, atol=1e-4)
    assert np.isfinite(r.velocity_limits).all() and np.isfinite(r.effort_limits).all()
    again = compile_robot(replace(get_robot(name)), cache_dir=cache)
    assert again.model_hash == r.model_hash
