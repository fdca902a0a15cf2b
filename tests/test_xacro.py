"""xacro -> URDF without ROS: $(find) across packages, args, errors; a xacro leg compiled end to end."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gbc_mj.errors import CompileError
from gbc_mj.robot import xacro as xmod
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.spec import FootSpec, MappingEntry, RobotSpec
from gbc_mj.robot.xacro import own_package, xacro_to_urdf

_NS = 'xmlns:xacro="http://ros.org/wiki/xacro"'


def _pkg(root: Path, name: str) -> Path:
    d = root / name
    (d / "urdf").mkdir(parents=True)
    (d / "package.xml").write_text(f"<package format='3'><name>{name}</name></package>")
    return d


@pytest.fixture()
def packages(tmp_path: Path) -> dict[str, Path]:
    """robot_pkg/urdf/robot.urdf.xacro includes $(find leg_pkg)/urdf/leg.xacro and a relative parts.xacro."""
    robot = _pkg(tmp_path, "robot_pkg")
    leg = _pkg(tmp_path / "elsewhere", "leg_pkg")
    (leg / "urdf" / "leg.xacro").write_text(f"""<robot {_NS}>
  <xacro:include filename="$(find leg_pkg)/urdf/inertial.xacro"/>
  <xacro:macro name="leg" params="side y length">
    <link name="${{side}}_shin"><xacro:unit_inertial/></link>
    <link name="${{side}}_foot"><xacro:unit_inertial/>
      <collision name="${{side}}_sole"><origin xyz="0 0 -0.02"/><geometry><box size="0.2 0.08 0.04"/></geometry>
      </collision>
      <visual><geometry><mesh filename="$(find leg_pkg)/meshes/${{side}}.stl"/></geometry></visual>
      <visual><geometry><mesh filename="package://leg_pkg/meshes/${{side}}.stl"/></geometry></visual></link>
    <joint name="${{side}}_hip_pitch_joint" type="revolute"><parent link="base"/><child link="${{side}}_shin"/>
      <origin xyz="0 ${{y}} 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="5"/></joint>
    <joint name="${{side}}_ankle_joint" type="revolute"><parent link="${{side}}_shin"/><child link="${{side}}_foot"/>
      <origin xyz="0 0 ${{-length}}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="5"/>
    </joint>
  </xacro:macro>
</robot>""")
    (leg / "urdf" / "inertial.xacro").write_text(f"""<robot {_NS}><xacro:macro name="unit_inertial">
  <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
</xacro:macro></robot>""")
    (robot / "urdf" / "parts.xacro").write_text(f"""<robot {_NS}>
  <link name="base"><xacro:unit_inertial/><collision><geometry><box size="0.1 0.3 0.1"/></geometry></collision>
  </link></robot>""")
    (robot / "urdf" / "robot.urdf.xacro").write_text(f"""<?xml version="1.0"?>
<robot {_NS} name="twoleg">
  <xacro:arg name="prefix" default=""/>
  <xacro:arg name="leg_length" default="0.4"/>
  <xacro:include filename="$(find leg_pkg)/urdf/leg.xacro"/>
  <xacro:include filename="parts.xacro"/>
  <link name="$(arg prefix)marker"/>
  <joint name="marker_joint" type="fixed"><parent link="base"/><child link="$(arg prefix)marker"/></joint>
  <xacro:leg side="left" y="0.1" length="$(arg leg_length)"/>
  <xacro:leg side="right" y="-0.1" length="$(arg leg_length)"/>
</robot>""")
    return {"robot_pkg": robot, "leg_pkg": leg}


def _entry(packages: dict[str, Path]) -> Path:
    return packages["robot_pkg"] / "urdf" / "robot.urdf.xacro"


def test_find_across_packages(packages: dict[str, Path]) -> None:
    text = xacro_to_urdf(_entry(packages), packages={"leg_pkg": packages["leg_pkg"]})
    root = ET.fromstring(text)
    assert root.get("name") == "twoleg"
    assert sorted(lk.get("name") for lk in root.findall("link")) == [
        "base",
        "left_foot",
        "left_shin",
        "marker",
        "right_foot",
        "right_shin",
    ]
    meshes = [m.get("filename") for m in root.iter("mesh")]
    # $(find) points into the real package (not the temporary mirror); package:// passes through untouched.
    assert str(packages["leg_pkg"] / "meshes" / "left.stl") in meshes
    assert "package://leg_pkg/meshes/left.stl" in meshes
    assert "gbc_mj_xacro_" not in text


def test_args(packages: dict[str, Path]) -> None:
    text = xacro_to_urdf(
        _entry(packages),
        packages={"leg_pkg": packages["leg_pkg"]},
        args={"prefix": "p_", "leg_length": "0.55"},
    )
    root = ET.fromstring(text)
    assert "p_marker" in [lk.get("name") for lk in root.findall("link")]
    ankle = next(j for j in root.findall("joint") if j.get("name") == "left_ankle_joint")
    assert ankle.find("origin").get("xyz") == "0 0 -0.55"  # type: ignore[union-attr]


def test_own_package_found_by_package_xml(packages: dict[str, Path]) -> None:
    assert own_package(_entry(packages)) == ("robot_pkg", packages["robot_pkg"])
    # robot_pkg's own $(find robot_pkg) works with no map at all.
    (packages["robot_pkg"] / "urdf" / "self.urdf.xacro").write_text(
        f'<robot {_NS} name="s"><xacro:include filename="$(find robot_pkg)/urdf/inc.xacro"/></robot>'
    )
    (packages["robot_pkg"] / "urdf" / "inc.xacro").write_text(f'<robot {_NS}><link name="only"/></robot>')
    text = xacro_to_urdf(packages["robot_pkg"] / "urdf" / "self.urdf.xacro")
    assert [lk.get("name") for lk in ET.fromstring(text).findall("link")] == ["only"]


def test_plain_xacro_without_find(tmp_path: Path) -> None:
    p = tmp_path / "plain.xacro"
    p.write_text(
        f'<robot {_NS} name="p"><xacro:property name="n" value="3"/><link name="l${{n*2}}"/></robot>'
    )
    assert ET.fromstring(xacro_to_urdf(p)).find("link").get("name") == "l6"  # type: ignore[union-attr]


def test_missing_package(packages: dict[str, Path]) -> None:
    with pytest.raises(
        CompileError,
        match=r"robot\.urdf\.xacro: xacro \$\(find leg_pkg\): package not mapped; "
        r"pass --package leg_pkg=DIR",
    ):
        xacro_to_urdf(_entry(packages))


@pytest.mark.parametrize(
    ("label", "body", "match"),
    [
        (
            "missing arg",
            '<link name="$(arg nope)"/>',
            r"bad\.xacro: xacro: Undefined substitution argument nope; "
            r"pass it with --xacro-arg",
        ),
        (
            "missing include",
            '<xacro:include filename="gone.xacro"/>',
            r"bad\.xacro: xacro failed: .*gone\.xacro",
        ),
        ("bad expression", '<link name="${1/0}"/>', r"bad\.xacro: xacro failed"),
        ("malformed", "<link name='a'>", r"bad\.xacro: xacro failed"),
    ],
)
def test_xacro_errors(tmp_path: Path, label: str, body: str, match: str) -> None:
    p = tmp_path / "bad.xacro"
    p.write_text(f'<robot {_NS} name="b">{body}</robot>')
    with pytest.raises(CompileError, match=match):
        xacro_to_urdf(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CompileError, match=r"absent\.xacro: xacro file not found"):
        xacro_to_urdf(tmp_path / "absent.xacro")


def test_xacro_leg_compiles_and_arg_changes_height(packages: dict[str, Path], tmp_path: Path) -> None:
    def spec(length: float) -> RobotSpec:
        return RobotSpec(
            name="twoleg",
            source=_entry(packages),
            root_body="base",
            feet=(
                FootSpec("left_foot", "left_foot", ("left_sole",)),
                FootSpec("right_foot", "right_foot", ("right_sole",)),
            ),
            mapping=(MappingEntry("Pelvis", "base"),),
            packages={"leg_pkg": packages["leg_pkg"]},
            xacro_args={"leg_length": str(length)},
        )

    a = compile_robot(spec(0.4), cache_dir=tmp_path / "c")
    b = compile_robot(spec(0.5), cache_dir=tmp_path / "c")
    assert a.model_hash != b.model_hash
    assert a.standing_root_height_m == pytest.approx(0.4 + 0.04, abs=1e-9)
    assert b.standing_root_height_m - a.standing_root_height_m == pytest.approx(0.1, abs=1e-9)
    assert a.dof_names == (
        "left_hip_pitch_joint",
        "left_ankle_joint",
        "right_hip_pitch_joint",
        "right_ankle_joint",
    )


def test_op3_xacro_to_urdf(shared_dir: Path) -> None:
    src = shared_dir / "models/robotis_op3_xacro/urdf/robotis_op3.urdf.xacro"
    root = ET.fromstring(xacro_to_urdf(src))  # $(find op3_description) from the package's own package.xml
    joints = root.findall("joint")
    assert len(root.findall("link")) == 23
    assert sum(j.get("type") == "revolute" for j in joints) == 20
    meshes = {m.get("filename") for m in root.iter("mesh")}
    assert "package://op3_description/meshes/body.stl" in meshes
    text = xacro_to_urdf(src, packages={"op3_description": src.parents[1]})  # explicit map: same result
    assert len(ET.fromstring(text).findall("link")) == 23


def test_disk_cache_follows_included_files(
    packages: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pk = {"leg_pkg": packages["leg_pkg"]}
    cache = tmp_path / "xc"
    first = xacro_to_urdf(_entry(packages), packages=pk, cache_dir=cache)
    assert len(list(cache.glob("*.json"))) == 1
    xmod._expand_cached.cache_clear()
    monkeypatch.setattr(xmod, "_expand", lambda *a: (_ for _ in ()).throw(AssertionError("re-expanded")))
    assert xacro_to_urdf(_entry(packages), packages=pk, cache_dir=cache) == first  # disk hit, no xacro run
    monkeypatch.undo()
    parts = packages["robot_pkg"] / "urdf" / "parts.xacro"  # an included file changes: the entry is stale
    parts.write_text(parts.read_text().replace('size="0.1 0.3 0.1"', 'size="0.1 0.3 0.2"'))
    os.utime(parts, ns=(parts.stat().st_atime_ns, parts.stat().st_mtime_ns + 10**9))
    second = xacro_to_urdf(_entry(packages), packages=pk, cache_dir=cache)
    assert 'size="0.1 0.3 0.2"' in second and second != first
    assert xacro_to_urdf(_entry(packages), packages=pk) == second  # the in-process memo sees it too
