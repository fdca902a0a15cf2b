"""Planted faults are caught by the right check; a clean clip passes every check."""

from __future__ import annotations

import numpy as np
import pytest
from _replay_fixtures import clean_motion

from gbc_mj.sim.replay import ReplayConfig, replay, replay_qpos
from gbc_mj.validate.checks import CheckConfig, _longest_run, _longest_runs, flight, joint_velocity
from gbc_mj.validate.report import evaluate_clip

CONTRACT = ("penetration", "flight", "foot_skating", "joint_limits", "joint_velocity", "root_velocity", "jerk",
            "torque", "balance", "self_collision")


def _report(robot, motion, grounding=True):
    return evaluate_clip(robot, motion, replay(robot, motion, ReplayConfig(grounding=grounding)), CheckConfig())


def _failed(report):
    return {k for k, c in report.checks.items() if not c.passed}


def test_clean_clip_passes_everything(g1, clean):
    rep = _report(g1, clean)
    assert set(CONTRACT) <= set(rep.checks)
    assert rep.verdict == "accepted", rep.reasons
    assert not _failed(rep)
    js = rep.to_json()
    assert set(js["checks"]["penetration"]) >= {"value", "threshold", "passed", "worst_frame", "unit"}
    # the torque check sees real leg loads: the residual was handed to the feet
    assert rep.checks["torque"].details["max_abs_torque_nm"] > 5.0


def test_root_lowered_5cm_is_penetration(g1, clean):
    """The check judges the clip as exported: planted faults are evaluated with simulator grounding off (as
    ``validate`` does on an existing file). Grounding is a correction the converter applies before export; it
    removes a constant height error by design, so the same fault with grounding on is repaired, not caught."""
    low = clean.replace(root_pos_w=clean.root_pos_w - [0, 0, 0.05])
    rep = _report(g1, low, grounding=False)
    assert "penetration" in _failed(rep)
    assert rep.checks["penetration"].value == pytest.approx(0.05, abs=2e-3)
    assert rep.checks["penetration"].details["flagged_fraction"] == 1.0  # every frame is 5 cm deep
    assert any(r.startswith("penetration:") for r in rep.reasons)
    assert "penetration" not in _failed(_report(g1, clean, grounding=False))
    # grounding on: the constant offset is measured and removed (median of stance soles, post/ground.py)
    base = replay(g1, clean, ReplayConfig())
    fixed = replay(g1, low, ReplayConfig())
    assert fixed.root_z_offset_m == pytest.approx(base.root_z_offset_m + 0.05, abs=1e-9)
    assert "penetration" not in _failed(_report(g1, low))
    # ... but a lowered stretch of 30 % of the frames (fewer than the median ignores) is still caught
    part = clean.root_pos_w.copy()
    part[100:190, 2] -= 0.05
    rep2 = _report(g1, clean.replace(root_pos_w=part))
    assert "penetration" in _failed(rep2)
    assert rep2.checks["penetration"].details["flagged_fraction"] == pytest.approx(0.3, abs=0.02)


def test_joint_past_limit_is_joint_limits(g1, clean):
    j = list(g1.dof_names).index("left_knee_joint")
    raw = clean.joint_pos_raw.copy()
    raw[50:150, j] = g1.joint_limits[j, 1] + 0.3
    pos = np.clip(raw, g1.joint_limits[:, 0], g1.joint_limits[:, 1])
    rep = _report(g1, clean.replace(joint_pos=pos, joint_pos_raw=raw))
    assert "joint_limits" in _failed(rep)
    c = rep.checks["joint_limits"]
    assert c.details["max_violation_rad"] == pytest.approx(0.3, abs=1e-9)
    assert c.details["worst_joint"] == "left_knee_joint" and c.details["violating_frames"] == 100


def test_dragged_feet_are_foot_skating(g1, clean):
    pos = clean.root_pos_w.copy()
    pos[:, 0] += 0.5 * np.arange(clean.num_frames) * clean.dt  # root (and both planted feet) slide at 0.5 m/s
    rep = _report(g1, clean.replace(root_pos_w=pos))
    assert "foot_skating" in _failed(rep)
    assert rep.checks["foot_skating"].details["mean_speed_mps"] == pytest.approx(0.5, abs=0.02)
    assert "flight" not in _failed(rep) and "penetration" not in _failed(rep)


def test_floating_1p5s_is_flight(g1, clean):
    pos = clean.root_pos_w.copy()
    n = int(round(1.5 / clean.dt))
    pos[100:100 + n, 2] += 0.2
    rep = _report(g1, clean.replace(root_pos_w=pos))
    assert "flight" in _failed(rep)
    assert rep.checks["flight"].value == pytest.approx(1.5 - clean.dt, abs=2 * clean.dt)
    assert rep.checks["flight"].details["nonballistic_flights"] >= 1


def test_ballistic_hop_is_not_rejected_by_flight(g1):
    m = clean_motion(g1, 200)
    t = np.arange(200) * m.dt
    z = np.zeros(200)
    air = (t >= 1.0) & (t <= 1.4)
    tt = t[air] - 1.0
    z[air] = 0.5 * 9.81 * tt * (0.4 - tt)  # a 0.4 s parabolic hop under gravity
    res = replay(g1, m.replace(root_pos_w=m.root_pos_w + np.c_[0 * z, 0 * z, z]), ReplayConfig())

    c = flight(res, CheckConfig(ballistic_min_s=0.1))
    assert c.passed and 0.2 < c.value < 0.45
    assert c.details["worst_ballistic_dev_mps2"] < 3.0


def _arm_in_torso(g1):
    """A left-arm pose (within limits) that puts the arm deep into the torso, found by a seeded search."""
    names = list(g1.dof_names)
    arm = [i for i, n in enumerate(names) if n.startswith("left_") and ("shoulder" in n or "elbow" in n)]
    rng = np.random.default_rng(0)
    q = np.tile(g1.default_qpos, (400, 1))
    for i in arm:
        q[:, g1.qpos_adr[i]] = rng.uniform(*g1.joint_limits[i], 400)
    res = replay_qpos(g1, q, 0.02, ReplayConfig(grounding=False, dynamics=False))
    k = int(np.argmax(res.self_collision_depth))
    assert res.self_collision_depth[k] > 0.06
    return arm, q[k, g1.qpos_adr[arm]]


def test_arm_through_torso_is_self_collision(g1, clean):
    arm, target = _arm_in_torso(g1)
    jp = clean.joint_pos.copy()
    w = np.clip((np.arange(clean.num_frames) - 50) / 50.0, 0, 1)[:, None]  # reach in over 1 s, then stay
    jp[:, arm] = (1 - w) * jp[:, arm] + w * target
    rep = _report(g1, clean.replace(joint_pos=jp, joint_pos_raw=jp))
    assert "self_collision" in _failed(rep)
    assert rep.checks["self_collision"].value > 0.05


def test_sped_up_5x_is_joint_velocity(g1, clean):
    fast = clean.replace(dt=clean.dt / 5)
    rep = _report(g1, fast)
    failed = _failed(rep)
    assert "joint_velocity" in failed
    assert rep.checks["joint_velocity"].details["longest_run_frames"] >= 3
    # the dynamic part of the torques grows with speed² (the static leg load stays)
    assert rep.checks["torque"].value > 1.5 * _report(g1, clean).checks["torque"].value


def test_joint_velocity_needs_three_consecutive_frames():
    q = np.zeros((50, 1))
    q[20:, 0] = 1.0  # one jump: |q̇| = 1/(2 dt) on two frames only
    c = joint_velocity(q, 0.02, np.array([10.0]), CheckConfig())
    assert c.value == pytest.approx(2.5) and c.passed and c.details["longest_run_frames"] == 2
    q2 = np.cumsum(np.r_[np.zeros(20), np.full(5, 0.3), np.zeros(25)])[:, None]  # 15 rad/s for 5 frames
    assert not joint_velocity(q2, 0.02, np.array([10.0]), CheckConfig()).passed


def test_longest_run():
    assert _longest_run(np.array([0, 1, 1, 0, 1, 1, 1, 0], bool)) == (3, 4)
    assert _longest_run(np.zeros(4, bool)) == (0, -1)


def test_longest_runs_per_column_match_the_single_column_scan():
    rng = np.random.default_rng(5)
    for _ in range(100):
        m = rng.random((int(rng.integers(1, 40)), int(rng.integers(1, 5)))) < rng.random()
        np.testing.assert_array_equal(_longest_runs(m), [_longest_run(m[:, j])[0] for j in range(m.shape[1])])
    assert _longest_runs(np.zeros((0, 3), bool)).tolist() == [0, 0, 0]
