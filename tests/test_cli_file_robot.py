"""`validate` and `view` without --robot judge a GBC file on the robot it names (issue 19 items 10, 11): a
registered robot (built-in or in $GBC_MJ_MODELS) is used, an unregistered one is exit 2 with the ways out."""

from __future__ import annotations

import json
from pathlib import Path

import _humanoid as hb
import numpy as np
import pytest
import torch

from gbc_mj import cli
from gbc_mj.export.gbc import save_gbc
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import get_robot
from gbc_mj.types import RobotMotion

FRAMES = 60
DT = 0.02  # [s]


def standing(robot, title: str) -> RobotMotion:  # type: ignore[no-untyped-def]
    """The robot standing still in its default pose, feet on the floor and in contact."""
    jp = np.tile(robot.default_joint_pos, (FRAMES, 1))
    return RobotMotion(robot=robot.name, dof_names=robot.dof_names, dt=DT, joint_pos=jp,
                       joint_pos_raw=jp.copy(),
                       root_pos_w=np.tile(robot.default_qpos[:3], (FRAMES, 1)),
                       root_quat_w=np.tile(robot.default_qpos[3:7], (FRAMES, 1)),
                       human_pose_aa=np.zeros((FRAMES, 66)), foot_names=robot.foot_names, title=title,
                       foot_contact=np.ones((FRAMES, len(robot.foot_names)), bool))


@pytest.fixture()
def run(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path):  # type: ignore
    monkeypatch.setattr(cli, "_COMMAND_MODULES", ("validate", "view"))
    monkeypatch.setenv("GBC_MJ_CACHE", str(tmp_path / "cache"))

    def go(*argv: str) -> tuple[int, str, str]:
        code = cli.main(list(argv))
        out = capsys.readouterr()
        return code, out.out, out.err

    return go


@pytest.fixture()
def files(tmp_path: Path, g1, h1) -> Path:
    d = tmp_path / "gbc"
    for robot in (g1, h1):
        save_gbc(d / f"{robot.name}_stand.pkl", standing(robot, f"{robot.name}_stand"), robot)
    return d


def _renamed(src: Path, dst: Path, robot: str) -> Path:
    d = torch.load(src, map_location="cpu", weights_only=False)
    d["robot"] = robot
    torch.save(d, dst)
    return dst


def test_validate_uses_the_files_robot(files: Path, run) -> None:  # type: ignore[no-untyped-def]
    """An H1 file is judged on H1 (it used to be judged on g1 and fail on its joint names), and a folder with
    files of two robots judges each on its own."""
    code, out, _ = run("validate", str(files / "h1_stand.pkl"), "--json")
    (rep,) = json.loads(out)["clips"]
    assert code == 0 and rep["robot"] == "h1" and rep["verdict"] == "accepted", rep["reasons"]
    code, out, _ = run("validate", str(files), "--json")
    robots = {r["clip"]: (r["robot"], r["verdict"]) for r in json.loads(out)["clips"]}
    assert code == 0 and robots == {"g1_stand": ("g1", "accepted"), "h1_stand": ("h1", "accepted")}
    (files / "broken.pkl").write_bytes(b"not a pickle")  # unreadable: a failed record, the others judged
    code, out, _ = run("validate", str(files), "--json")
    verdicts = {r["clip"]: (r["robot"], r["verdict"]) for r in json.loads(out)["clips"]}
    assert code == 0 and verdicts["h1_stand"] == ("h1", "accepted") and verdicts["broken"][1] == "failed"
    code, out, err = run("validate", str(files / "h1_stand.pkl"), "--robot", "g1", "--json")  # --robot wins
    assert code == 2 and out == "" and "h1_stand.pkl" in err


@pytest.mark.parametrize("command", ["validate", "view"])
def test_unregistered_robot_exit_2(files: Path, tmp_path: Path, run, command: str) -> None:  # type: ignore
    bad = _renamed(files / "g1_stand.pkl", tmp_path / "gr1t1_walk.pkl", "gr1t1")
    extra = ["--save", str(tmp_path / "x.rrd")] if command == "view" else []
    code, out, err = run(command, str(bad), *extra)
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1
    assert "gr1t1_walk.pkl: made for robot 'gr1t1', which is not registered" in lines[0]
    assert "--robot" in lines[0] and "$GBC_MJ_MODELS" in lines[0]
    sneaky = _renamed(files / "g1_stand.pkl", tmp_path / "sneaky.pkl", str(tmp_path / "evil.urdf"))
    code, _, err = run(command, str(sneaky), *extra)
    assert code == 2 and "not registered" in err  # a path in a file is never opened as a description


def test_robot_registered_in_models_env(files: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        run) -> None:  # type: ignore[no-untyped-def]
    """A user's robot in a $GBC_MJ_MODELS folder is found by the name in its files (view and validate), and
    the built-in robots stay available beside it (a g1 file still validates)."""
    models = tmp_path / "my_models"
    (models / "gr1bot").mkdir(parents=True)
    (models / "gr1bot" / "gr1bot.urdf").write_text(hb.humanoid_urdf(hb.GR1T1, robot_name="gr1bot"))
    (models / "gr1bot" / "robot.toml").write_text(
        'description = "gr1bot.urdf"\nroot_body = "base"\n'
        '[[feet]]\nname = "left_foot"\nbody = "l_foot_roll"\n'
        '[[feet]]\nname = "right_foot"\nbody = "r_foot_roll"\n'
        '[[mapping]]\nhuman = "Pelvis"\nrobot = "base"\n'
    )
    monkeypatch.setenv("GBC_MJ_MODELS", str(models))
    robot = compile_robot(get_robot("gr1bot"))
    save_gbc(files / "gr1bot_stand.pkl", standing(robot, "gr1bot_stand"), robot)
    code, out, _ = run("validate", str(files), "--json")
    robots = {r["clip"]: r["robot"] for r in json.loads(out)["clips"]}
    assert code == 0 and robots == {"g1_stand": "g1", "h1_stand": "h1", "gr1bot_stand": "gr1bot"}
    rrd = tmp_path / "gr1bot.rrd"
    code, out, _ = run("view", str(files / "gr1bot_stand.pkl"), "--save", str(rrd), "--json")
    assert code == 0 and json.loads(out)["robot"] == "gr1bot" and rrd.stat().st_size > 0
