"""`gbc-mj validate` on GBC files written by the project: verdicts, JSON schema, exit codes, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from _replay_fixtures import clean_motion

from gbc_mj import cli
from gbc_mj.cli import main
from gbc_mj.export.gbc import save_gbc


def _with_contacts(m):
    return m.replace(foot_contact=np.ones((m.num_frames, len(m.foot_names)), bool))


@pytest.fixture(autouse=True)
def _only_validate(monkeypatch):
    """Build the parser with just this command (the other command modules belong to other stages)."""
    monkeypatch.setattr(cli, "_COMMAND_MODULES", ("validate",))


@pytest.fixture()
def files(g1, tmp_path):
    good = _with_contacts(clean_motion(g1, 150, title="good"))
    save_gbc(tmp_path / "good.pkl", good, g1)
    low = good.replace(root_pos_w=good.root_pos_w - [0, 0, 0.06], title="sunk")
    save_gbc(tmp_path / "sub" / "sunk.pkl", low, g1)
    return tmp_path


def _run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_single_good_file(files, capsys):
    code, out, _ = _run(capsys, "validate", str(files / "good.pkl"), "--robot", "g1", "--json")
    assert code == 0
    doc = json.loads(out)
    (rep,) = doc["clips"]
    assert rep["verdict"] == "accepted" and rep["reasons"] == []
    assert {"clip", "verdict", "reasons", "frames", "fps", "robot", "checks", "retarget", "contacts",
            "timings_s"} <= set(rep)
    assert rep["frames"] == 150 and rep["fps"] == pytest.approx(50.0)
    for name in ("penetration", "flight", "foot_skating", "joint_limits", "joint_velocity", "root_velocity",
                 "jerk", "torque", "balance", "self_collision"):
        assert set(rep["checks"][name]) >= {"value", "threshold", "passed", "worst_frame", "unit"}
    assert rep["contacts"]["sim_vs_heuristic_agreement"] == pytest.approx(1.0)


def test_folder_strict_and_rejected(files, capsys):
    code, out, _ = _run(capsys, "validate", str(files), "--robot", "g1", "--json")
    assert code == 0
    by = {r["clip"]: r for r in json.loads(out)["clips"]}
    assert by["good"]["verdict"] == "accepted"
    assert by["sunk"]["verdict"] == "rejected"
    assert any(r.startswith("penetration:") for r in by["sunk"]["reasons"])
    code, _, _ = _run(capsys, "validate", str(files), "--robot", "g1", "--json", "--strict")
    assert code == 3
    code, _, _ = _run(capsys, "validate", str(files / "good.pkl"), "--robot", "g1", "--strict")
    assert code == 0


def _tamper(src, dst, fn):
    d = torch.load(src, map_location="cpu", weights_only=False)
    fn(d)
    torch.save(d, dst)


@pytest.mark.parametrize("how, match", [
    (lambda d: d.pop("actions"), "actions"),
    (lambda d: d["trans"].__setitem__((3, 0), float("nan")), "NaN"),
    (lambda d: d.__setitem__("trans", d["trans"][:, :2]), "shape"),
    (lambda d: d.__setitem__("dof_names", ["nope"] + list(d["dof_names"][1:])), "missing"),
])
def test_bad_files_exit_2_or_failed_in_a_folder(files, capsys, tmp_path, how, match):
    bad = tmp_path / "bad.pkl"
    _tamper(files / "good.pkl", bad, how)
    code, out, err = _run(capsys, "validate", str(bad), "--robot", "g1", "--json")
    assert code == 2 and out == ""
    assert "bad.pkl" in err and match.lower() in err.lower()
    code, out, _ = _run(capsys, "validate", str(tmp_path), "--robot", "g1", "--json")
    assert code == 0
    by = {r["clip"]: r for r in json.loads(out)["clips"]}
    assert by["bad"]["verdict"] == "failed" and match.lower() in by["bad"]["reasons"][0].lower()


def test_missing_path_exits_2(tmp_path, capsys):
    code, _, err = _run(capsys, "validate", str(tmp_path / "none.pkl"), "--robot", "g1")
    assert code == 2 and "none.pkl" in err
