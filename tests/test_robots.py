"""Robot configs (robot.toml schema), the registry, resolve_robot, name rules, and the ``gbc-mj robot`` CLI."""

from __future__ import annotations

import json
import os
import re
from dataclasses import replace
from pathlib import Path

import _humanoid as hb
import mujoco
import pytest
from _contract import CONTRACT_INFO_KEYS

from gbc_mj import cli
from gbc_mj.errors import ConfigError, UnknownRobot
from gbc_mj.robot.model import mirror_name
from gbc_mj.robot.registry import (
    DEFAULT_ROBOT,
    get_robot,
    list_robots,
    load_robot_config,
    models_dir,
    models_dirs,
    resolve_robot,
)
from gbc_mj.robot.spec import FootSpec, MappingEntry, name_tokens, side_of, spec_to_toml

LEG_URDF = """<robot name="leg">
  <link name="base_link"><inertial><mass value="2"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0"
    iyz="0"/></inertial><collision><geometry><box size="0.2 0.3 0.1"/></geometry></collision></link>
  {legs}
</robot>"""
LEG = """<link name="{s}_knee_link"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0"
    ixz="0" iyz="0"/></inertial></link>
  <link name="{s}_ankle_link"><inertial><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0"
    ixz="0" iyz="0"/></inertial><collision name="{s}_sole"><origin xyz="0 0 -0.02"/><geometry>
    <box size="0.2 0.08 0.04"/></geometry></collision></link>
  <joint name="{s}_knee_joint" type="revolute"><parent link="base_link"/><child link="{s}_knee_link"/>
    <origin xyz="0 {y} -0.05"/><axis xyz="0 1 0"/><limit lower="-1" upper="2" effort="50" velocity="10"/></joint>
  <joint name="{s}_ankle_joint" type="revolute"><parent link="{s}_knee_link"/><child link="{s}_ankle_link"/>
    <origin xyz="0 0 -0.4"/><axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="20" velocity="8"/></joint>"""


def write_leg(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = d / "leg.urdf"
    p.write_text(LEG_URDF.format(legs=LEG.format(s="left", y=0.1) + LEG.format(s="right", y=-0.1)))
    return p


FULL_TOML = """
name = "legbot"
description = "leg.urdf"
root_body = "base_link"
checkpoint = "legbot.pt"
[xacro_args]
flag = true
[packages]
meshes_pkg = "assets"
[[feet]]
name = "left_foot"
body = "left_ankle_link"
geoms = ["left_sole"]
site_pos = [0.0, 0.0, -0.04]
[[feet]]
name = "right_foot"
body = "right_ankle_link"
[[mapping]]
human = "Pelvis"
robot = "base_link"
[[mapping]]
human = "left_knee"
robot = "left_knee_link"
offset = [0.0, 0.01, 0.0]
weight = 2
[mirror]
pairs = [["left_knee_joint", "right_knee_joint"]]
signs = { left_ankle_joint = -1 }
[default_pose]
left_knee_joint = 0.3
contact_exclusions = [["left_knee_link", "right_knee_link"]]
"""


@pytest.fixture()
def models(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "models"
    write_leg(d / "legbot")
    (d / "legbot" / "robot.toml").write_text(FULL_TOML)
    write_leg(d / "other")
    (d / "other" / "robot.toml").write_text(
        'description = "leg.urdf"\n[[feet]]\nname = "l"\nbody = "left_ankle_link"\n'
    )
    monkeypatch.setenv("GBC_MJ_MODELS", str(d))
    monkeypatch.setenv("GBC_MJ_CACHE", str(tmp_path / "cache"))
    return d


def test_full_config_parsed(models: Path) -> None:
    spec = load_robot_config(models / "legbot" / "robot.toml")
    assert spec.name == "legbot" and spec.root_body == "base_link"
    assert spec.source == models / "legbot" / "leg.urdf"
    assert spec.checkpoint == models / "legbot" / "legbot.pt"
    assert spec.packages == {"meshes_pkg": models / "legbot" / "assets"}
    assert spec.xacro_args == {"flag": "true"}
    assert spec.feet == (
        FootSpec("left_foot", "left_ankle_link", ("left_sole",), (0.0, 0.0, -0.04)),
        FootSpec("right_foot", "right_ankle_link", (), None),
    )
    assert spec.mapping == (
        MappingEntry("Pelvis", "base_link"),
        MappingEntry("left_knee", "left_knee_link", (0.0, 0.01, 0.0), 2.0),
    )
    assert spec.mirror_pairs == (("left_knee_joint", "right_knee_joint"),)
    assert spec.mirror_signs == {"left_ankle_joint": -1}
    assert spec.default_pose == {"left_knee_joint": 0.3}
    assert spec.contact_exclusions == (("left_knee_link", "right_knee_link"),)
    assert spec.config_path == models / "legbot" / "robot.toml"


def test_root_body_derived_when_absent(models: Path) -> None:
    spec = load_robot_config(models / "other" / "robot.toml")
    assert spec.name == "leg" and spec.root_body == "base_link"


_BAD = [
    ("toml", "name = ", r"robot\.toml: not valid TOML"),
    (
        "unknown key",
        'description = "leg.urdf"\nroot_body = "b"\nfeets = []',
        r"robot\.toml: key 'feets': unknown key",
    ),
    ("no description", 'root_body = "b"', r"robot\.toml: key 'description': is required"),
    (
        "suffix",
        'description = "leg.stl"\nroot_body = "b"',
        r"key 'description': leg\.stl: must end in \.urdf",
    ),
    (
        "name type",
        'description = "leg.urdf"\nroot_body = "b"\nname = 3',
        r"key 'name': must be a non-empty string",
    ),
    (
        "foot key",
        'description = "leg.urdf"\nroot_body = "b"\n[[feet]]\nname = "l"\nbody = "x"\nsite = 1',
        r"key 'feet\[0\]\.site': unknown",
    ),
    (
        "foot body",
        'description = "leg.urdf"\nroot_body = "b"\n[[feet]]\nname = "l"',
        r"key 'body': is required",
    ),
    (
        "site_pos",
        'description = "leg.urdf"\nroot_body = "b"\n[[feet]]\nname = "l"\nbody = "x"\nsite_pos = [1, 2]',
        r"key 'feet\[0\]\.site_pos': must be 3 finite numbers",
    ),
    (
        "foot dup",
        'description = "leg.urdf"\nroot_body = "b"\n[[feet]]\nname = "l"\nbody = "x"\n[[feet]]\nname = "l"\n'
        'body = "y"',
        r"key 'feet': foot names must be unique",
    ),
    (
        "human",
        'description = "leg.urdf"\nroot_body = "b"\n[[mapping]]\nhuman = "Tail"\nrobot = "b"',
        r"key 'mapping\[0\]\.human': unknown human joint 'Tail'",
    ),
    (
        "root first",
        'description = "leg.urdf"\nroot_body = "b"\n[[mapping]]\nhuman = "L_Knee"\nrobot = "b"',
        r"key 'mapping\[0\]\.human': entry 0 must be the pelvis/root pair",
    ),
    (
        "weight",
        'description = "leg.urdf"\nroot_body = "b"\n[[mapping]]\nhuman = "Pelvis"\nrobot = "b"\nweight = -1',
        r"key 'mapping\[0\]\.weight': must be a finite number >= 0",
    ),
    (
        "signs",
        'description = "leg.urdf"\nroot_body = "b"\n[mirror]\nsigns = { a = 2 }',
        r"key 'mirror\.signs'",
    ),
    ("pairs", 'description = "leg.urdf"\nroot_body = "b"\n[mirror]\npairs = [["a"]]', r"key 'mirror\.pairs'"),
    ("pose", 'description = "leg.urdf"\nroot_body = "b"\n[default_pose]\na = "x"', r"key 'default_pose'"),
    (
        "excl",
        'description = "leg.urdf"\nroot_body = "b"\ncontact_exclusions = ["a"]',
        r"key 'contact_exclusions'",
    ),
]


@pytest.mark.parametrize(("label", "text", "match"), _BAD, ids=[b[0] for b in _BAD])
def test_bad_config(tmp_path: Path, label: str, text: str, match: str) -> None:
    p = tmp_path / "robot.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_robot_config(p)


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml: robot config not found"):
        load_robot_config(tmp_path / "nope.toml")


def test_registry(models: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """$GBC_MJ_MODELS adds its robots to the built-in ones (issue 19 item 11: it used to replace them)."""
    monkeypatch.delenv("GBC_MJ_MODELS")
    builtin = list_robots()
    assert builtin and models_dirs() == (models_dir(),)
    monkeypatch.setenv("GBC_MJ_MODELS", str(models))
    assert models_dirs() == (models, models_dir())
    assert list_robots() == tuple(sorted({"legbot", "other", *builtin}))
    assert get_robot("legbot").name == "legbot"
    assert get_robot(DEFAULT_ROBOT).source.is_relative_to(models_dir())  # the built-in default still resolves
    avail = ", ".join(list_robots())
    with pytest.raises(UnknownRobot, match=rf"unknown robot 'nobot'; available: {avail} \(in {models}, "):
        get_robot("nobot")
    with pytest.raises(UnknownRobot, match=r"available: .*legbot, other"):
        resolve_robot("nobot")
    # several folders (os.pathsep); on a name in two, the first folder wins
    second = tmp_path / "second"
    write_leg(second / "legbot")
    feet = '[[feet]]\nname = "l"\nbody = "left_ankle_link"\n'
    (second / "legbot" / "robot.toml").write_text(f'name = "second_legbot"\ndescription = "leg.urdf"\n{feet}')
    write_leg(second / "third")
    (second / "third" / "robot.toml").write_text(f'description = "leg.urdf"\n{feet}')
    monkeypatch.setenv("GBC_MJ_MODELS", f"{second}{os.pathsep}{models}")
    assert get_robot("legbot").name == "second_legbot"
    assert get_robot("other").source.parent == models / "other"
    assert {"third", "legbot", "other", *builtin} == set(list_robots())


def test_resolve_robot_variants(models: Path, tmp_path: Path) -> None:
    leg = write_leg(tmp_path / "loose")
    derived = resolve_robot(str(leg))
    assert derived.name == "leg" and derived.root_body == "base_link"
    assert [(f.name, f.body) for f in derived.feet] == [
        ("left_foot", "left_ankle_link"),
        ("right_foot", "right_ankle_link"),
    ]
    assert [(m.human, m.robot) for m in derived.mapping] == [
        ("Pelvis", "base_link"),
        ("L_Knee", "left_knee_link"),
        ("L_Ankle", "left_ankle_link"),
        ("L_Toe", "left_ankle_link"),
        ("R_Knee", "right_knee_link"),
        ("R_Ankle", "right_ankle_link"),
        ("R_Toe", "right_ankle_link"),
    ]
    with_cfg = resolve_robot(
        leg, config=models / "legbot" / "robot.toml", packages={"extra": tmp_path}, xacro_args={"k": "v"}
    )
    assert with_cfg.source == leg.resolve() and with_cfg.name == "legbot"  # SRC wins over the config's file
    assert with_cfg.packages["extra"] == tmp_path and with_cfg.xacro_args == {"flag": "true", "k": "v"}
    by_name = resolve_robot("legbot", config=models / "other" / "robot.toml")
    assert by_name.source == models / "other" / "leg.urdf"
    with pytest.raises(UnknownRobot, match=r"missing\.urdf: robot description not found"):
        resolve_robot(tmp_path / "missing.urdf")


def test_default_robot_is_builtin() -> None:
    names = list_robots()
    if not names:
        pytest.skip("no built-in robots yet")
    assert DEFAULT_ROBOT == "g1" and DEFAULT_ROBOT in names
    assert resolve_robot().name == DEFAULT_ROBOT


@pytest.mark.parametrize(
    ("name", "tokens", "side"),
    [
        ("left_hip_yaw_joint", ["left", "hip", "yaw", "joint"], "L"),
        ("r_ank_roll", ["r", "ank", "roll"], "R"),
        ("LHipPitch", ["l", "hip", "pitch"], "L"),
        ("waist_yaw_joint", ["waist", "yaw", "joint"], None),
        ("RShoulderRoll", ["r", "shoulder", "roll"], "R"),
        ("torso", ["torso"], None),
    ],
)
def test_name_rules(name: str, tokens: list[str], side: str | None) -> None:
    assert name_tokens(name) == tokens and side_of(name) == side


@pytest.mark.parametrize(
    ("name", "partner"),
    [
        ("left_knee", "right_knee"),
        ("hip_l", "hip_r"),
        ("LHip", "RHip"),
        ("Left_Arm", "Right_Arm"),
        ("l_el", "r_el"),
        ("waist", "waist"),
        ("leg_left_1", "leg_right_1"),
        ("roll", "roll"),
    ],
)
def test_mirror_name(name: str, partner: str) -> None:
    pool = {"right_knee", "hip_r", "RHip", "Right_Arm", "r_el", "waist", "leg_right_1", "roll"}
    assert mirror_name(name, pool | {name}) == partner


# ----------------------------------------------------------------------------------------------- CLI
@pytest.fixture()
def run_cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]):  # type: ignore[no-untyped-def]
    monkeypatch.setattr(cli, "_COMMAND_MODULES", ("robot",))  # other commands are not under test here

    def run(*argv: str) -> tuple[int, str, str]:
        try:
            code = cli.main(list(argv))
        except SystemExit as exc:  # argparse usage errors exit 2 from inside parse_args
            code = int(exc.code or 0)
        out, err = capsys.readouterr()
        return code, out, err

    return run


def test_cli_list(models: Path, run_cli) -> None:  # type: ignore[no-untyped-def]
    code, out, _ = run_cli("robot", "list", "--json")
    assert code == 0
    rows = {r["name"]: r for r in json.loads(out)["robots"]}
    assert (rows["legbot"]["dof_count"], rows["other"]["dof_count"]) == (4, 4)
    assert rows["legbot"]["source"] == str(models / "legbot" / "leg.urdf")
    assert DEFAULT_ROBOT in rows and rows[DEFAULT_ROBOT]["source"].startswith("models/")  # built-ins stay


def test_cli_info_and_compile(models: Path, tmp_path: Path, run_cli) -> None:  # type: ignore[no-untyped-def]
    code, out, _ = run_cli("robot", "info", "legbot", "--json")
    assert code == 0
    info = json.loads(out)
    assert CONTRACT_INFO_KEYS <= set(info)
    assert info["nq"] == 11 and info["feet"] == ["left_foot", "right_foot"]
    assert (
        info["velocity_limits"]["left_knee_joint"] == 10.0
        and info["effort_limits"]["left_ankle_joint"] == 20.0
    )
    leg = write_leg(tmp_path / "loose")
    code, out, _ = run_cli(
        "robot", "compile", str(leg), "--out", str(tmp_path / "out"), "--json", "--package", f"x={tmp_path}"
    )
    assert code == 0
    xml = tmp_path / "out" / "leg.xml"
    assert json.loads(out)["mjcf"] == str(xml)
    m = mujoco.MjModel.from_xml_path(str(xml))
    assert m.geom("floor") and m.site("left_foot_site") and m.joint("root")
    code, out, _ = run_cli("robot", "info", str(leg))
    assert code == 0 and "4 dof" in out


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (("robot", "info", "nobot"), r"unknown robot 'nobot'"),
        (("robot", "info", "/nonexistent/x.urdf"), r"x\.urdf: robot description not found"),
        (("robot", "info", "legbot", "--package", "novalue"), r"expected NAME=VALUE"),
        (("robot", "compile", "legbot"), r"--out"),
    ],
)
def test_cli_errors(models: Path, run_cli, argv: tuple[str, ...], match: str) -> None:  # type: ignore[no-untyped-def]
    code, out, err = run_cli(*argv)
    last = err.strip().splitlines()[-1]
    assert code == 2 and out == "" and last.startswith("gbc-mj: error:") and re.search(match, last)


def _own_robot(tmp_path: Path) -> Path:
    """A robot TOML in cfg/ naming a GR1T1-style description in desc/ (relative to the TOML's folder)."""
    (tmp_path / "desc").mkdir()
    (tmp_path / "desc" / "gr1.urdf").write_text(hb.humanoid_urdf(hb.GR1T1, robot_name="gr1"))
    (tmp_path / "cfg").mkdir()
    toml = tmp_path / "cfg" / "my_robot.toml"
    toml.write_text(
        'name = "my_robot"\ndescription = "../desc/gr1.urdf"\n'
        '[[feet]]\nname = "left_foot"\nbody = "l_foot_roll"\n'
        '[[feet]]\nname = "right_foot"\nbody = "r_foot_roll"\n'
        '[[mapping]]\nhuman = "Pelvis"\nrobot = "base"\n'
        '[[mapping]]\nhuman = "L_Knee"\nrobot = "l_shank_pitch"\n'
    )
    return toml


def test_robot_toml_as_source(  # type: ignore[no-untyped-def]
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_cli
) -> None:
    """Issue 19 item 9: a robot TOML stands for the robot (its description relative to the TOML's folder),
    as SRC / --robot or as --config alone; with another --config, or missing, it is bad input."""
    monkeypatch.setenv("GBC_MJ_CACHE", str(tmp_path / "cache"))
    toml = _own_robot(tmp_path)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    rel = os.path.relpath(toml)
    spec = resolve_robot(rel)
    assert spec == load_robot_config(toml) and spec.source == tmp_path / "desc" / "gr1.urdf"
    for argv in (("robot", "info", rel, "--json"), ("robot", "info", "--config", rel, "--json")):
        code, out, _ = run_cli(*argv)
        info = json.loads(out)
        assert code == 0 and info["name"] == "my_robot" and info["source"] == str(spec.source)
        rows = [{"human": "Pelvis", "robot": "base"}, {"human": "L_Knee", "robot": "l_shank_pitch"}]
        assert info["mapping"] == rows
        assert "R_Knee" in info["unmapped_limbs"]
    code, out, err = run_cli("robot", "info", rel, "--config", rel)
    assert code == 2 and out == "" and "drop --config" in err
    code, out, err = run_cli("robot", "info", "nope.toml")
    assert code == 2 and "nope.toml: robot config not found" in err.strip().splitlines()[-1]


def test_write_config_round_trip(  # type: ignore[no-untyped-def]
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_cli
) -> None:
    """``robot info SRC --write-config FILE`` writes the guessed config as a TOML that reads back to the same
    robot (the README's own-robot path); it never overwrites."""
    monkeypatch.setenv("GBC_MJ_CACHE", str(tmp_path / "cache"))
    urdf = tmp_path / "desc" / "bot.urdf"
    urdf.parent.mkdir()
    urdf.write_text(hb.humanoid_urdf(hb.MEANINGLESS))
    out_toml = tmp_path / "cfg" / "bot.toml"
    out_toml.parent.mkdir()
    code, out, _ = run_cli("robot", "info", str(urdf), "--write-config", str(out_toml), "--json")
    assert code == 0 and json.loads(out)["config_written"] == str(out_toml)
    guessed, written = resolve_robot(urdf), load_robot_config(out_toml)
    assert 'description = "../desc/bot.urdf"' in out_toml.read_text()
    assert replace(written, config_path=None) == guessed
    code, _, err = run_cli("robot", "info", str(urdf), "--write-config", str(out_toml))
    assert code == 2 and "does not overwrite" in err
    g1 = get_robot("g1")  # every schema field of a full config survives the round trip
    g1_toml = tmp_path / "g1.toml"
    g1_toml.write_text(spec_to_toml(g1, tmp_path))
    assert replace(load_robot_config(g1_toml), config_path=None) == replace(g1, config_path=None)
