"""Issue 19 items 6 and 14: the exported actions are judged by ``joint_limits``; a failure reason names the
criterion that failed with its own value and threshold; ``worst_joint`` is a joint name."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from _replay_fixtures import clean_motion

import gbc_mj.cli
from gbc_mj.cli import main
from gbc_mj.export.gbc import save_gbc
from gbc_mj.sim.replay import ReplayConfig, replay
from gbc_mj.types import ClipReport
from gbc_mj.validate.checks import CheckConfig, joint_limits
from gbc_mj.validate.report import evaluate_clip


def _report(robot, motion, grounding=False):
    res = replay(robot, motion, ReplayConfig(grounding=grounding))
    return evaluate_clip(robot, motion, res, CheckConfig())


def _reason(report, name):
    found = [r for r in report.reasons if r.startswith(name + ":")]
    assert len(found) == 1, report.reasons
    return found[0]


# -- item 6: exported actions ----------------------------------------------------------------------------

def test_exported_actions_past_a_limit_fail_joint_limits(g1, tmp_path, capsys, monkeypatch):
    """Whatever ``actions_orig`` says: the file's ``actions`` are what a robot is driven with."""
    monkeypatch.setattr(gbc_mj.cli, "_COMMAND_MODULES", ("validate",))
    good = clean_motion(g1, 150, title="good")
    good = good.replace(foot_contact=np.ones((good.num_frames, len(good.foot_names)), bool))
    save_gbc(tmp_path / "good.pkl", good, g1)
    d = torch.load(tmp_path / "good.pkl", map_location="cpu", weights_only=False)
    j = list(d["dof_names"]).index("left_hip_pitch_joint")
    hi = float(g1.joint_limits[list(g1.dof_names).index("left_hip_pitch_joint"), 1])
    d["actions"][:, j] = hi + 0.3  # the file's own actions; actions_orig stays
    torch.save(d, tmp_path / "pushed.pkl")

    assert main(["validate", str(tmp_path), "--robot", "g1", "--json"]) == 0
    by = {Path(r["provenance"]["file"]).stem: r for r in json.loads(capsys.readouterr().out)["clips"]}
    assert by["good"]["checks"]["joint_limits"]["passed"]
    assert "exported_worst_joint" not in by["good"]["checks"]["joint_limits"]["details"]  # none to name
    c = by["pushed"]["checks"]["joint_limits"]
    assert c["passed"] is False and by["pushed"]["verdict"] == "rejected"
    assert c["details"]["exported_worst_joint"] == "left_hip_pitch_joint"
    assert c["details"]["exported_max_violation_rad"] == pytest.approx(0.3, abs=1e-5)
    assert c["details"]["clamped_ok"] == 0.0
    reason = next(r for r in by["pushed"]["reasons"] if r.startswith("joint_limits:"))
    assert "exported actions" in reason and "left_hip_pitch_joint" in reason


def test_exported_rule_is_its_own_threshold():
    """Pre-clamp output inside the 5 % allowance; the same violation in the exported actions fails."""
    limits = np.array([[-1.0, 1.0], [-1.0, 1.0]])
    q = np.zeros((100, 2))
    raw = q.copy()
    raw[:3, 1] = 1.2  # 3 % of frames: allowed for the pre-clamp output
    assert joint_limits(raw, limits, CheckConfig(), q, dof_names=("a", "b")).passed
    c = joint_limits(q, limits, CheckConfig(), raw, dof_names=("a", "b"))
    assert not c.passed and c.details["exported_worst_joint"] == "b"
    assert c.reason is not None and "exported actions: 0.03 of frames" in c.reason
    assert "vs threshold 0 " in c.reason
    assert joint_limits(q, limits, CheckConfig(exported_limit_max_fraction=0.05), raw).passed  # configurable


# -- item 14: the criterion that failed, and joint names --------------------------------------------------

def test_penetration_failing_on_its_fraction_says_so(g1, clean):
    part = clean.root_pos_w.copy()
    part[100:190, 2] -= 0.02  # 2 cm deep (under the 5 cm depth threshold) on 30 % of the frames
    rep = _report(g1, clean.replace(root_pos_w=part))
    c = rep.checks["penetration"]
    assert not c.passed and c.value < c.threshold  # the headline criterion passed
    reason = _reason(rep, "penetration")
    assert "of frames deeper than 0.01 m vs threshold 0.05" in reason
    assert f"{c.value:.4g} m vs threshold" not in reason


def test_hover_failing_as_non_ballistic_says_so(g1, clean):
    pos = clean.root_pos_w.copy()
    pos[100:115, 2] += 0.2  # 0.3 s floating at a constant height: short, but not a fall
    rep = _report(g1, clean.replace(root_pos_w=pos))
    c = rep.checks["flight"]
    assert not c.passed and c.value < c.threshold
    reason = _reason(rep, "flight")
    assert "non-ballistic" in reason and "vs threshold 3 m/s²" in reason
    assert "s vs threshold 1" not in reason


def test_joint_velocity_reason_names_the_run_and_joint_names_everywhere(g1, clean):
    rep = _report(g1, clean.replace(dt=clean.dt / 5), grounding=True)
    reason = _reason(rep, "joint_velocity")
    assert "consecutive frames above 1x the velocity limit vs threshold 3 consecutive frames" in reason
    names = set(g1.dof_names)
    for name in ("joint_velocity", "torque"):
        assert rep.checks[name].details["worst_joint"] in names
    js = json.loads(json.dumps(rep.to_json()))
    assert js["checks"]["torque"]["details"]["worst_joint"] in names
    assert js["checks"]["joint_velocity"]["reason"] == reason
    back = ClipReport.from_json(js)
    worst = rep.checks["joint_velocity"].details["worst_joint"]
    assert back.checks["joint_velocity"].details["worst_joint"] == worst
    assert back.checks["joint_velocity"].reason == reason
