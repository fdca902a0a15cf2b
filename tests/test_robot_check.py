"""``gbc-mj robot check`` (issue 19 item 12): self-contacts in the zero and default poses, feet flat on the
floor, joint limits, limbs without mapping rows; exit 0 clean, 3 problems, 2 broken description."""

from __future__ import annotations

import json
import re
from pathlib import Path

import _humanoid as hb
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gbc_mj import cli
from gbc_mj.robot.check import geom_points


@pytest.fixture()
def run_cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]):  # type: ignore
    monkeypatch.setattr(cli, "_COMMAND_MODULES", ("robot",))
    monkeypatch.setenv("GBC_MJ_CACHE", str(tmp_path / "cache"))

    def run(*argv: str) -> tuple[int, dict | None, str, str]:
        try:
            code = cli.main(list(argv))
        except SystemExit as exc:
            code = int(exc.code or 0)
        out, err = capsys.readouterr()
        return code, json.loads(out) if "--json" in argv and out.strip() else None, out, err

    return run


def _bot(tmp_path: Path, **defects: object) -> Path:
    p = tmp_path / "bot.urdf"
    p.write_text(hb.humanoid_urdf(hb.MEANINGLESS, hb.Defects(**defects)))  # type: ignore[arg-type]
    return p


@pytest.mark.parametrize("robot", ["g1", "h1"])
def test_builtin_robots_are_clean(run_cli, robot: str) -> None:  # type: ignore[no-untyped-def]
    code, doc, _, _ = run_cli("robot", "check", robot, "--json")
    assert code == 0 and doc["clean"] and doc["problems"] == [] and doc["self_contacts"] == []
    assert [f["name"] for f in doc["feet"]] == ["left_foot", "right_foot"]
    assert all(f["flat"] and f["on_floor"] for f in doc["feet"]) and doc["unlimited_joints"] == []
    assert doc["unmapped_limbs"] == [] and doc["warnings"] == []


def test_clean_test_humanoid(tmp_path: Path, run_cli) -> None:  # type: ignore[no-untyped-def]
    code, doc, out, _ = run_cli("robot", "check", str(_bot(tmp_path)))
    assert code == 0 and doc is None and ": clean" in out.splitlines()[0]


def test_broken_robot_named_problems(tmp_path: Path, run_cli) -> None:  # type: ignore[no-untyped-def]
    """An upper-arm box inside the torso, a tilted left sole and a continuous elbow: exit 3, each named."""
    code, doc, _, _ = run_cli(
        "robot", "check", str(_bot(tmp_path, arm_into_torso=True, foot_pitch_rad=0.2, continuous_joint=True)),
        "--json",
    )
    assert code == 3 and not doc["clean"]
    torso, upper_arm = hb.link_name(hb.MEANINGLESS, "torso", None), hb.link_name(hb.MEANINGLESS, "sh3", "l")
    assert {(c["pose"], frozenset((c["body_a"], c["body_b"]))) for c in doc["self_contacts"]} == {
        ("zero", frozenset((torso, upper_arm))),
        ("default", frozenset((torso, upper_arm))),
    }
    assert all(c["depth_m"] > 0 for c in doc["self_contacts"])
    feet = {f["name"]: f for f in doc["feet"]}
    assert not feet["left_foot"]["flat"] and feet["right_foot"]["flat"]
    elbow = hb.link_name(hb.MEANINGLESS, "elbow", "l") + "_joint"
    assert doc["unlimited_joints"] == [elbow]
    text = "\n".join(doc["problems"])
    assert f"{torso}" in text and f"{upper_arm}" in text and "foot left_foot is not flat" in text
    assert f"joint {elbow} has no limits" in text
    assert any(elbow in w and "velocity" in w for w in doc["warnings"])


def test_floating_foot(tmp_path: Path, run_cli) -> None:  # type: ignore[no-untyped-def]
    """A left sole shorter by LIFT: the standing height puts the right foot on the floor, the left floats."""
    lift = 0.01
    code, doc, _, _ = run_cli("robot", "check", str(_bot(tmp_path, lift_left_foot_m=lift)), "--json")
    feet = {f["name"]: f for f in doc["feet"]}
    assert code == 3 and feet["left_foot"]["lowest_m"] == pytest.approx(lift, abs=1e-6)
    assert not feet["left_foot"]["on_floor"] and feet["right_foot"]["on_floor"]
    assert all(f["flat"] for f in doc["feet"])
    assert doc["problems"] == [p for p in doc["problems"] if p.startswith("foot left_foot is 10.0 mm above")]


def test_unmapped_limbs_from_config(tmp_path: Path, run_cli) -> None:  # type: ignore[no-untyped-def]
    _bot(tmp_path)
    cfg = tmp_path / "few.toml"
    knees = (("L_Knee", "knee", "l"), ("R_Knee", "knee", "r"))
    legs = {h: hb.link_name(hb.MEANINGLESS, r, s) for h, r, s in knees}
    rows = "".join(f'[[mapping]]\nhuman = "{h}"\nrobot = "{b}"\n' for h, b in legs.items())
    cfg.write_text(
        f'description = "bot.urdf"\nroot_body = "link1"\n[[feet]]\nname = "left_foot"\n'
        f'body = "{hb.link_name(hb.MEANINGLESS, "ankle2", "l")}"\n'
        f'[[mapping]]\nhuman = "Pelvis"\nrobot = "link1"\n{rows}'
    )
    code, doc, _, _ = run_cli("robot", "check", "--config", str(cfg), "--json")
    assert code == 3 and doc["unmapped_limbs"] == [
        j for j in ("L_Hip", "L_Ankle", "L_Shoulder", "L_Elbow", "L_Wrist",
                    "R_Hip", "R_Ankle", "R_Shoulder", "R_Elbow", "R_Wrist")
    ]
    assert any(p.startswith("no mapping row for L_Hip, L_Ankle") for p in doc["problems"])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('<robot name="x"><link name="a"/>', r"bot\.urdf: malformed XML"),
        ('<robot name="x"><link name="a"><collision><geometry><mesh filename="nowhere.stl"/></geometry>'
         "</collision></link></robot>", r"bot\.urdf: link 'a' collision mesh"),
    ],
)
def test_broken_description_exit_2(tmp_path: Path, run_cli, text: str, match: str) -> None:  # type: ignore
    p = tmp_path / "bot.urdf"
    p.write_text(text)
    code, _, out, err = run_cli("robot", "check", str(p), "--json")
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1 and re.search(match, lines[0])
    code, _, _, err = run_cli("robot", "check", str(tmp_path / "missing.urdf"))
    assert code == 2 and "missing.urdf: robot description not found" in err


def test_geom_points_reach_the_lowest_point(rng: np.random.Generator) -> None:
    """The sampled points of each primitive include its lowest point: their minimum height equals MuJoCo's
    own geom-plane distance for random orientations (exact for box, sphere, capsule, ellipsoid; the
    cylinder's rim is sampled)."""
    xml = """<mujoco><worldbody><geom name="floor" type="plane" size="1 1 .1"/>
      <body name="b" pos="0 0 1"><freejoint/>
        <geom type="box" size=".1 .05 .02"/><geom type="sphere" size=".07"/>
        <geom type="capsule" size=".03 .1"/><geom type="ellipsoid" size=".05 .08 .12"/>
        <geom type="cylinder" size=".04 .09"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    tol = {int(mujoco.mjtGeom.mjGEOM_CYLINDER): 0.04 * (1 - np.cos(np.pi / 16)) + 1e-9}  # rim sampling
    for _ in range(20):
        q = Rotation.random(random_state=rng.integers(1 << 31)).as_quat()
        d.qpos[3:7] = [q[3], q[0], q[1], q[2]]
        mujoco.mj_kinematics(m, d)
        for g in range(1, m.ngeom):
            want = mujoco.mj_geomDistance(m, d, 0, g, 10.0, np.zeros(6))
            got = geom_points(m, d, g)[:, 2].min()
            assert got == pytest.approx(want, abs=tol.get(int(m.geom_type[g]), 1e-9))
