"""The guessed config of a bare description (issue 19 item 8): limbs from the kinematic tree and the zero-pose
geometry, names only where they say, and a warning for every limb without a mapping row."""

from __future__ import annotations

import json
import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import _humanoid as hb
import pytest

from gbc_mj import cli
from gbc_mj.robot.compile import compile_robot, description_text, write_mjcf
from gbc_mj.robot.derive import TOE_BACK_FRACTION, matches
from gbc_mj.robot.registry import get_robot, resolve_robot
from gbc_mj.robot.spec import LIMB_JOINTS, unmapped_limbs


@pytest.fixture(autouse=True)
def _cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GBC_MJ_CACHE", str(tmp_path / "cache"))


def _write(tmp_path: Path, scheme: dict[str, str], name: str = "bot", **defects: object) -> Path:
    p = tmp_path / f"{name}.urdf"
    p.write_text(hb.humanoid_urdf(scheme, hb.Defects(**defects), robot_name=name))  # type: ignore[arg-type]
    return p


def _roles(scheme: dict[str, str]) -> dict[str, tuple[str, str | None]]:
    """link name -> (role, side "l"/"r"/None) of the test humanoid."""
    out = {hb.link_name(scheme, r, None): (r, None) for r in ("pelvis", "waist", "torso", "head")}
    for role in hb.EXPECTED_ROLES.values():
        for r in role:
            out.update({hb.link_name(scheme, r, s): (r, s) for s in ("l", "r")})
    for r in ("hip1", "sh1", "sh3"):
        out.update({hb.link_name(scheme, r, s): (r, s) for s in ("l", "r")})
    return out


@pytest.mark.parametrize("scheme_name", ["GR1T1", "COMMON", "MEANINGLESS"])
def test_every_limb_found(tmp_path: Path, scheme_name: str) -> None:
    """GR1T1 names (thigh/shank/upper_arm/lower_arm/hand: the old name rules found 7 rows), other common
    words with ``_l``/``_r`` sides, and link1..link28 (only the tree and the geometry can tell): every limb
    row sits on the body whose origin is that joint, on its own side; the feet are the sole links."""
    scheme = getattr(hb, scheme_name)
    spec = resolve_robot(_write(tmp_path, scheme))
    roles = _roles(scheme)
    rows = {m.human: roles[m.robot] for m in spec.mapping}
    assert unmapped_limbs(spec) == []
    assert rows["Pelvis"] == ("pelvis", None)
    for joint in LIMB_JOINTS:
        role, side = rows[joint]
        assert role in hb.EXPECTED_ROLES[f"L_{joint[2:]}"], (joint, role)
        assert side == joint[0].lower(), joint
    assert rows["Spine"] == ("torso", None) and rows["Head"] == ("head", None)
    # toes: on the foot body, on the sole, TOE_BACK_FRACTION of its length behind its front
    front = hb.SOLE_X + hb.SOLE_LENGTH / 2
    toe_x = front - TOE_BACK_FRACTION * hb.SOLE_LENGTH
    for s in ("L", "R"):
        (toe,) = [m for m in spec.mapping if m.human == f"{s}_Toe"]
        assert roles[toe.robot] == ("ankle2", s.lower())
        assert toe.offset == pytest.approx((toe_x, 0.0, -hb.FOOT_DROP), abs=1e-6)
    assert [(f.name, roles[f.body]) for f in spec.feet] == [
        ("left_foot", ("ankle2", "l")),
        ("right_foot", ("ankle2", "r")),
    ]
    compile_robot(spec)  # the guess compiles


def test_mjcf_source_same_guess(tmp_path: Path) -> None:
    """An MJCF (the compiled artifact of the link1..link28 robot) gets the same guess as its URDF."""
    urdf = _write(tmp_path, hb.MEANINGLESS)
    from_urdf = resolve_robot(urdf)
    xml = write_mjcf(compile_robot(from_urdf), tmp_path / "mjcf")
    from_xml = resolve_robot(xml)
    assert xml.suffix == ".xml" and from_xml.source == xml.resolve()
    assert from_xml.mapping == from_urdf.mapping and from_xml.feet == from_urdf.feet


def _renamed_g1(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """The built-in G1 description with every link renamed link<k>, every joint j<k>, no geom names."""
    spec = get_robot("g1")
    root = ET.fromstring(description_text(spec.source, spec.packages, spec.xacro_args))
    links = {el.get("name"): f"link{k}" for k, el in enumerate(root.iter("link"))}
    for el in root.iter("link"):
        el.set("name", links[el.get("name")])
        for c in el.iter("collision"):
            c.attrib.pop("name", None)
    for k, el in enumerate(root.iter("joint")):
        el.set("name", f"j{k}")
        for tag in ("parent", "child"):
            el.find(tag).set("link", links[el.find(tag).get("link")])
    p = tmp_path / "anon.urdf"
    p.write_text(ET.tostring(root, encoding="unicode"))
    return p, links


def test_g1_without_names_matches_its_config(tmp_path: Path, g1) -> None:
    """With every name gone, the tree and the geometry alone find the shipped G1 config's limb bodies and
    feet (hips on the roll link in line with the knee, shoulders on the roll link, wrists on the last wrist
    link)."""
    path, links = _renamed_g1(tmp_path)
    guess = resolve_robot(path)
    cfg = get_robot("g1")
    want = {m.human: links[m.robot] for m in cfg.mapping if m.human in LIMB_JOINTS}
    got = {m.human: m.robot for m in guess.mapping if m.human in LIMB_JOINTS}
    assert got == want and len(got) == len(LIMB_JOINTS)
    assert [f.body for f in guess.feet] == [links[f.body] for f in cfg.feet]
    assert {m.human: m.robot for m in guess.mapping}["Spine"] == links["torso_link"]
    # the toe point: the config's along the sole, on the sole's bottom face (the config's sits 1 cm above it)
    sole = g1.model.geom("left_foot_sole")  # the session's G1 (conftest): compiled from this same config
    bottom = float(sole.pos[2] - sole.size[2])
    want_toe = {m.human: m.offset for m in cfg.mapping if m.human.endswith("_Toe")}
    got_toe = {m.human: m.offset for m in guess.mapping if m.human.endswith("_Toe")}
    assert set(got_toe) == set(want_toe) == {"L_Toe", "R_Toe"}
    for h, off in got_toe.items():
        assert off == pytest.approx((*want_toe[h][:2], bottom), abs=1e-6)


def test_builtin_names_and_missing_rows_warned(caplog: pytest.LogCaptureFixture) -> None:
    """By names, G1's guess equals its config's limb rows; H1 has no wrist link (its config maps the wrist as
    a point on the elbow link), so the guess leaves the wrists out and says so."""
    for name in ("g1", "h1"):
        cfg = get_robot(name)
        with caplog.at_level(logging.WARNING, logger="gbc_mj.robot.registry"):
            caplog.clear()
            guess = resolve_robot(cfg.source)
        want = {m.human: m.robot for m in cfg.mapping if m.human in LIMB_JOINTS}
        got = {m.human: m.robot for m in guess.mapping if m.human in LIMB_JOINTS}
        missing = unmapped_limbs(guess)
        assert {h: b for h, b in want.items() if h not in missing} == got
        assert unmapped_limbs(cfg) == []
        if name == "g1":
            assert missing == [] and not caplog.records
        else:
            assert missing == ["L_Wrist", "R_Wrist"]
            assert any("no mapping row for L_Wrist, R_Wrist" in r.getMessage() for r in caplog.records)


@pytest.fixture()
def run_cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]):  # type: ignore[no-untyped-def]
    monkeypatch.setattr(cli, "_COMMAND_MODULES", ("robot",))

    def run(*argv: str) -> tuple[int, str, str]:
        try:
            code = cli.main(list(argv))
        except SystemExit as exc:
            code = int(exc.code or 0)
        out, err = capsys.readouterr()
        return code, out, err

    return run


def test_robot_info_reports_unmapped_limbs(  # type: ignore[no-untyped-def]
    tmp_path: Path, run_cli, caplog: pytest.LogCaptureFixture
) -> None:
    """A robot whose arms have no links named or shaped like arms: ``robot info`` lists the rows and warns."""
    leg = tmp_path / "legs.urdf"
    text = hb.humanoid_urdf(hb.GR1T1)
    root = ET.fromstring(text)
    arm_roles = ("sh1", "sh2", "sh3", "elbow", "wrist1", "wrist2")
    arm_links = {hb.link_name(hb.GR1T1, r, s) for r in arm_roles for s in ("l", "r")}
    doomed = [el for el in root if el.get("name") in arm_links]
    doomed += [el for el in root.iter("joint") if el.find("child").get("link") in arm_links]
    for el in doomed:
        root.remove(el)
    leg.write_text(ET.tostring(root, encoding="unicode"))
    code, out, _ = run_cli("robot", "info", str(leg), "--json")
    info = json.loads(out)
    arms = [j for j in LIMB_JOINTS if j.split("_")[1] in ("Shoulder", "Elbow", "Wrist")]
    assert code == 0 and info["unmapped_limbs"] == arms
    assert {"human": "L_Knee", "robot": "l_shank_pitch"} in info["mapping"]
    caplog.clear()
    code, out, _ = run_cli("robot", "info", str(leg))
    assert code == 0 and "warning: no mapping row for L_Shoulder" in out
    assert any("no mapping row for L_Shoulder" in r.getMessage() for r in caplog.records)  # logged as well


@pytest.mark.parametrize(
    ("name", "patterns", "hit"),
    [
        ("l_upper_arm_pitch", (("upper", "arm"),), True),
        ("UpperArmLeft", (("upper", "arm"),), True),
        ("l_lower_arm_pitch", (("upper", "arm"),), False),
        ("forearm_r", (("forearm",),), True),
        ("shoulders", (("shoulder",),), True),
        ("el_r", (("el",),), True),
        ("elastic", (("el",),), False),  # short words match whole tokens only
        ("r_shank_pitch", (("knee",), ("shank",)), True),
    ],
)
def test_name_patterns(name: str, patterns: tuple[tuple[str, ...], ...], hit: bool) -> None:
    assert matches(name, patterns) is hit
