"""The built-in robots (models/g1, models/h1): they expand, compile, stand, and carry Unitree's published figures.

Oracles: a handful of joint figures, the dof names and the total masses are hard-coded below from Unitree's
URDFs (unitree_ros @ d6f13aad, BSD-3-Clause; see models/<robot>/NOTICE). When ../shared is present, every joint
is also compared with the Unitree URDF itself.
"""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
import xacro

from gbc_mj.robot.registry import DEFAULT_ROBOT, list_robots

REPO = Path(__file__).resolve().parents[1]
ROBOTS = ("g1", "h1")

_LEG_G1 = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
_ARM_G1 = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")
_LEG_H1 = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle")
_ARM_H1 = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
DOF_NAMES = {
    "g1": {f"{s}_{j}_joint" for s in ("left", "right") for j in _LEG_G1 + _ARM_G1}
    | {"waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"},
    "h1": {f"{s}_{j}_joint" for s in ("left", "right") for j in _LEG_H1 + _ARM_H1} | {"torso_joint"},
}
# joint: (lower [rad], upper [rad], velocity [rad/s], effort [N m]) as published by Unitree.
PUBLISHED_JOINTS = {
    "g1": {
        "left_knee_joint": (-0.087267, 2.8798, 20.0, 139.0),
        "right_hip_roll_joint": (-2.9671, 0.5236, 20.0, 139.0),
        "left_hip_pitch_joint": (-2.5307, 2.8798, 32.0, 88.0),
        "waist_roll_joint": (-0.52, 0.52, 30.0, 35.0),
        "left_shoulder_roll_joint": (-1.5882, 2.2515, 37.0, 25.0),
        "right_wrist_yaw_joint": (-1.614429558, 1.614429558, 22.0, 5.0),
        "left_ankle_pitch_joint": (-0.87267, 0.5236, 30.0, 35.0),
    },
    "h1": {
        "left_knee_joint": (-0.26, 2.05, 14.0, 300.0),
        "right_hip_pitch_joint": (-3.14, 2.53, 23.0, 200.0),
        "left_ankle_joint": (-0.87, 0.52, 9.0, 40.0),
        "torso_joint": (-2.35, 2.35, 23.0, 200.0),
        "right_shoulder_yaw_joint": (-4.45, 1.3, 20.0, 18.0),
        "left_shoulder_roll_joint": (-0.34, 3.11, 9.0, 40.0),
    },
}
# Sum of the link masses in Unitree's URDFs [kg] (g1_29dof_rev_1_0.urdf, h1.urdf).
PUBLISHED_MASS_KG = {"g1": 33.34, "h1": 59.34}
UNITREE_URDF = {"g1": "models/unitree_g1/g1_29dof_rev_1_0.urdf", "h1": "models/unitree_h1/urdf/h1.urdf"}
TOUCH_TOL_M = 1e-3  # issue 2: lowest foot geometry on the floor within 1 mm


@pytest.fixture(scope="module")
def compiled(request: pytest.FixtureRequest) -> dict[str, object]:
    """The session's built-in robots (conftest ``g1``, ``h1``), by name."""
    return {name: request.getfixturevalue(name) for name in ROBOTS}


def _collision_geoms(m: mujoco.MjModel, floor: int) -> list[int]:
    return [g for g in range(m.ngeom) if g != floor and (m.geom_contype[g] or m.geom_conaffinity[g])]


def _pose(robot, joint_pos: np.ndarray) -> mujoco.MjData:  # type: ignore[no-untyped-def]
    """MjData at ``joint_pos`` with the root raised so the lowest collision geometry just touches the floor."""
    m = robot.model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_qpos
    d.qpos[robot.qpos_adr] = joint_pos
    mujoco.mj_kinematics(m, d)
    fromto = np.zeros(6)
    low = min(mujoco.mj_geomDistance(m, d, g, robot.floor_geom_id, 10.0, fromto)
              for g in _collision_geoms(m, robot.floor_geom_id))
    root_adr = m.jnt_qposadr[m.body_jntadr[robot.root_body_id]]
    d.qpos[root_adr + 2] -= low + 2e-4  # sink 0.2 mm so touching geoms register as contacts
    mujoco.mj_kinematics(m, d)
    mujoco.mj_collision(m, d)
    return d


def _self_contacts(m: mujoco.MjModel, d: mujoco.MjData, floor: int) -> list[tuple[str, str]]:
    return [(m.geom(c.geom[0]).name, m.geom(c.geom[1]).name) for c in d.contact[:d.ncon] if floor not in c.geom]


def test_registry_lists_builtins() -> None:
    assert set(ROBOTS) <= set(list_robots())
    assert DEFAULT_ROBOT == "g1"


@pytest.mark.parametrize("name", ROBOTS)
def test_xacro_expands_to_primitive_urdf(name: str) -> None:
    src = REPO / "models" / name / f"{name}.urdf.xacro"
    text = src.read_text()
    assert "$(find" not in text and "package://" not in text
    root = ET.fromstring(xacro.process_file(str(src)).toprettyxml(indent="  "))
    joints = root.findall("joint")
    assert {j.get("type") for j in joints} == {"revolute"}  # no fixed links for fusestatic to drop
    assert {j.get("name") for j in joints} == DOF_NAMES[name]
    for j in joints:
        lim = j.find("limit")
        assert lim is not None and float(lim.get("velocity")) > 0 and float(lim.get("effort")) > 0
    assert not root.findall(".//mesh")
    for link in root.findall("link"):
        assert link.find("inertial/mass") is not None, link.get("name")


@pytest.mark.parametrize("name", ROBOTS)
def test_compiles_with_dof_names_and_published_figures(name: str, compiled: dict) -> None:
    r = compiled[name]
    assert len(r.dof_names) == {"g1": 29, "h1": 19}[name]
    assert set(r.dof_names) == DOF_NAMES[name]
    assert not np.any(r.model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    for joint, (lo, hi, vel, eff) in PUBLISHED_JOINTS[name].items():
        i = r.dof_names.index(joint)
        np.testing.assert_allclose(r.joint_limits[i], [lo, hi], atol=1e-6, err_msg=joint)  # MJCF text: 6 digits
        assert r.velocity_limits[i] == pytest.approx(vel), joint
        assert r.effort_limits[i] == pytest.approx(eff), joint
    assert abs(r.mass_kg - PUBLISHED_MASS_KG[name]) <= 0.10 * PUBLISHED_MASS_KG[name]
    assert r.model.body(r.root_body_id).name == "pelvis"
    assert r.mapping_body_ids[0] == r.root_body_id


@pytest.mark.parametrize("name", ROBOTS)
def test_stands_on_floor_at_default_pose(name: str, compiled: dict) -> None:
    r = compiled[name]
    m = r.model
    d = mujoco.MjData(m)
    d.qpos[:] = r.default_qpos
    mujoco.mj_kinematics(m, d)
    fromto = np.zeros(6)
    foot_geoms = [g for gs in r.foot_geom_ids for g in gs]
    lowest_foot = min(mujoco.mj_geomDistance(m, d, g, r.floor_geom_id, 1.0, fromto) for g in foot_geoms)
    assert abs(lowest_foot) <= TOUCH_TOL_M
    others = [g for g in _collision_geoms(m, r.floor_geom_id) if g not in foot_geoms]
    assert min(mujoco.mj_geomDistance(m, d, g, r.floor_geom_id, 1.0, fromto) for g in others) > 0.05
    # Soles flat: every foot body's z axis is vertical.
    for gs in r.foot_geom_ids:
        zaxis = d.xmat[m.geom_bodyid[gs[0]]].reshape(3, 3)[:, 2]
        assert zaxis[2] > np.cos(1e-3)
    # Contacts, with the robot lowered to just touch (0.2 mm) so resting corners register.
    d = _pose(r, r.default_joint_pos)
    for gs in r.foot_geom_ids:
        n = sum(1 for c in d.contact[:d.ncon] if r.floor_geom_id in c.geom and (c.geom[0] in gs or c.geom[1] in gs))
        assert n >= 3, (name, gs, n)
    assert _self_contacts(m, d, r.floor_geom_id) == []


@pytest.mark.parametrize("name", ROBOTS)
def test_no_self_contact_at_zero_pose_and_near_default(name: str, compiled: dict) -> None:
    r = compiled[name]
    m = r.model
    d = _pose(r, np.zeros(len(r.dof_names)))
    assert _self_contacts(m, d, r.floor_geom_id) == []
    rng = np.random.default_rng(3)
    for _ in range(40):  # the default pose is not marginal: +-0.05 rad on every joint stays contact-free
        q = np.clip(r.default_joint_pos + rng.uniform(-0.05, 0.05, len(r.dof_names)),
                    r.joint_limits[:, 0], r.joint_limits[:, 1])
        d = _pose(r, q)
        assert _self_contacts(m, d, r.floor_geom_id) == [], q


@pytest.mark.parametrize("name", ROBOTS)
def test_self_collision_is_detected_between_limbs(name: str, compiled: dict) -> None:
    """Collision geometry is live: crossing the legs (hip roll inwards) makes the shanks collide."""
    r = compiled[name]
    q = r.default_joint_pos.copy()
    q[r.dof_names.index("left_hip_roll_joint")] = r.joint_limits[r.dof_names.index("left_hip_roll_joint"), 0]
    q[r.dof_names.index("right_hip_roll_joint")] = r.joint_limits[r.dof_names.index("right_hip_roll_joint"), 1]
    d = _pose(r, q)
    pairs = _self_contacts(r.model, d, r.floor_geom_id)
    assert any("left" in a and "right" in b or "right" in a and "left" in b for a, b in pairs), pairs


@pytest.mark.parametrize("name", ROBOTS)
def test_left_right_symmetric(name: str, compiled: dict) -> None:
    """At the default pose every right body is the left body mirrored in the sagittal plane (y -> -y)."""
    r = compiled[name]
    m = r.model
    d = _pose(r, r.default_joint_pos)
    for b in range(m.nbody):
        bname = m.body(b).name
        if not bname.startswith("left_"):
            continue
        rb = m.body("right_" + bname[5:]).id
        np.testing.assert_allclose(d.xpos[rb], d.xpos[b] * [1, -1, 1], atol=1e-4, err_msg=bname)
        assert m.body_mass[rb] == pytest.approx(m.body_mass[b])
    for left_site, right_site in itertools.pairwise(r.foot_site_ids):
        np.testing.assert_allclose(d.site_xpos[right_site], d.site_xpos[left_site] * [1, -1, 1], atol=1e-4)


@pytest.mark.parametrize("name", ROBOTS)
def test_matches_unitree_urdf(name: str, compiled: dict, shared_dir: Path) -> None:
    """Every joint's origin, axis, limits, velocity and effort, and the total mass, equal Unitree's URDF."""
    root = ET.parse(shared_dir / UNITREE_URDF[name]).getroot()

    ours = ET.fromstring(xacro.process_file(str(REPO / "models" / name / f"{name}.urdf.xacro")).toprettyxml())
    ref = {j.get("name"): j for j in root.findall("joint") if j.get("type") == "revolute"}
    mine = {j.get("name"): j for j in ours.findall("joint")}
    assert set(ref) == set(mine)

    def vec(el: ET.Element | None, attr: str) -> np.ndarray:
        return np.array([float(v) for v in (el.get(attr) if el is not None else "0 0 0").split()])

    for jn, rj in ref.items():
        mj = mine[jn]
        assert mj.find("parent").get("link") == rj.find("parent").get("link"), jn
        assert mj.find("child").get("link") == rj.find("child").get("link"), jn
        np.testing.assert_allclose(vec(mj.find("origin"), "xyz"), vec(rj.find("origin"), "xyz"), atol=1e-9)
        np.testing.assert_allclose(vec(mj.find("origin"), "rpy"), vec(rj.find("origin"), "rpy"), atol=1e-9)
        np.testing.assert_allclose(vec(mj.find("axis"), "xyz"), vec(rj.find("axis"), "xyz"), atol=1e-12)
        for key in ("lower", "upper", "velocity", "effort"):
            assert float(mj.find("limit").get(key)) == pytest.approx(float(rj.find("limit").get(key))), (jn, key)
    # Links not lumped with a fixed child carry the published mass, COM and diagonal inertia.
    ref_links = {ln.get("name"): ln.find("inertial") for ln in root.findall("link")}
    lumped = {j.find("parent").get("link") for j in root.findall("joint")
              if j.get("type") == "fixed" and ref_links.get(j.find("child").get("link")) is not None}
    checked = 0
    for link in ours.findall("link"):
        ln = link.get("name")
        if ln in lumped:
            continue
        mi, ri = link.find("inertial"), ref_links[ln]
        assert float(mi.find("mass").get("value")) == pytest.approx(float(ri.find("mass").get("value"))), ln
        np.testing.assert_allclose(vec(mi.find("origin"), "xyz"), vec(ri.find("origin"), "xyz"), atol=1e-9)
        for key in ("ixx", "iyy", "izz"):
            assert float(mi.find("inertia").get(key)) == pytest.approx(float(ri.find("inertia").get(key))), ln
        checked += 1
    assert checked >= len(ref) - 4
    ref_mass = sum(float(m.get("value")) for m in root.findall("link/inertial/mass"))
    assert compiled[name].mass_kg == pytest.approx(ref_mass, rel=1e-3)
    assert ref_mass == pytest.approx(PUBLISHED_MASS_KG[name], abs=0.01)
