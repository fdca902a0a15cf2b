"""Exact contact-wrench feasibility (gbc_mj.sim.wrench): the closed-form cone against the generator LP, the
fast path against the per-frame LP reference on the same frames, and the torque/balance checks built on
them."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from _replay_fixtures import clean_motion
from scipy.optimize import linprog

from gbc_mj.config import PipelineConfig
from gbc_mj.load.amass import motion_from_arrays
from gbc_mj.pipeline import ClipJob, ClipProcessor
from gbc_mj.samples import SampleSpec, sample_clips
from gbc_mj.sim import wrench as W
from gbc_mj.sim.dynamics import replay_dynamics
from gbc_mj.sim.replay import ReplayConfig, replay
from gbc_mj.types import ClipReport
from gbc_mj.validate.checks import CheckConfig, balance, torque


def _generator_lp_feasible(w: np.ndarray, half_x: float, half_y: float, mu: float) -> bool:
    corners = np.array([[sx * half_x, sy * half_y, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    gens = np.array([[sx * mu, sy * mu, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
    a = np.array([np.r_[g, np.cross(p, g)] for p in corners for g in gens]).T
    return linprog(np.zeros(16), A_eq=a, b_eq=w, bounds=(0, None), method="highs").status == 0


def test_rectangle_cone_equals_the_corner_pyramids(rng: np.random.Generator) -> None:
    """Caron et al.'s 16 inequalities accept exactly the wrenches the four corners' friction pyramids can
    make: combinations of the generators (inside), perturbed ones and random ones (either side), against the
    LP."""
    hx, hy, mu = 0.1, 0.035, 0.8
    corners = np.array([[sx * hx, sy * hy, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    gens = np.array([[sx * mu, sy * mu, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
    a = np.array([np.r_[g, np.cross(p, g)] for p in corners for g in gens]).T
    inside = outside = 0
    for i in range(300):
        if i % 3 == 0:
            w = a @ (rng.exponential(size=16) * (rng.random(16) < 0.5))
        elif i % 3 == 1:
            w = a @ rng.exponential(size=16) + rng.normal(size=6) * np.r_[0.3, 0.3, 0.3, 0.02, 0.02, 0.02]
        else:
            w = np.r_[rng.normal(size=2) * 0.6, 1.0 + rng.random(), rng.normal(size=3) * 0.06]
        closed = W.cwc_violation(w[None, :3], w[None, 3:], np.array([hx]), np.array([hy]), mu)[0] <= 1e-9
        assert closed == _generator_lp_feasible(w, hx, hy, mu), w
        inside += closed
        outside += not closed
    assert inside > 50 and outside > 50


def _lean(robot, frames: int = 120):
    """Standing, then lifting the left foot (hip/knee flexion) and leaning: double support, single support,
    ZMP leaving the sole (infeasible frames) and feet partly on edges as the leg swings up."""
    m = clean_motion(robot, frames)
    names = list(robot.dof_names)
    jp = np.array(m.joint_pos)
    s = np.clip((np.arange(frames) - 30) / 30.0, 0.0, 1.0)
    jp[:, names.index("left_hip_pitch_joint")] -= 0.6 * s
    jp[:, names.index("left_knee_joint")] += 1.0 * s
    jp[:, names.index("waist_roll_joint")] += 0.3 * np.clip((np.arange(frames) - 70) / 30.0, 0.0, 1.0)
    return m.replace(joint_pos=jp, joint_pos_raw=jp.copy())


@pytest.fixture(scope="module")
def lean_replay(g1):
    rep = replay(g1, _lean(g1))
    return rep, replay_dynamics(g1, rep)


def _agree(fast: W.ContactWrench, ref: W.ContactWrench) -> None:
    np.testing.assert_array_equal(fast.status, ref.status)
    ex = fast.exact
    np.testing.assert_allclose(fast.torque_ratio[ex], ref.torque_ratio[ex], rtol=1e-6, atol=1e-9)
    feas = fast.status == W.FEASIBLE
    assert np.all(fast.torque_ratio[feas] >= ref.torque_ratio[feas] - 1e-9)   # elsewhere an upper bound


def test_fast_path_equals_the_lp_reference_on_the_same_frames(g1, lean_replay) -> None:
    rep, dyn = lean_replay
    fast = W.contact_wrench(g1, rep, dyn)
    ref = W.contact_wrench_reference(g1, rep, dyn)
    counts = np.bincount(ref.status, minlength=3)
    assert counts[W.FEASIBLE] > 20 and counts[W.INFEASIBLE] > 5            # the clip exercises both
    single = rep.foot_contact_sim.sum(axis=1) == 1
    # one foot: the torques are unique
    assert single.sum() > 20 and fast.exact[single].all()
    _agree(fast, ref)
    # asking for the exact maximum: the LPs on the largest bounds make it the reference's
    exact = W.contact_wrench(g1, rep, dyn, W.WrenchConfig(max_lp_frames=200))
    _agree(exact, ref)
    judged = ref.status != W.INFEASIBLE
    assert exact.max_exact
    assert exact.torque_ratio[judged].max() == pytest.approx(ref.torque_ratio[judged].max(), rel=1e-6)


def test_batched_lp_equals_the_per_frame_lp(g1, lean_replay) -> None:
    rep, dyn = lean_replay
    fr, in_contact, _ = W._prepare(g1, rep, dyn, W.WrenchConfig())
    sel = np.flatnonzero(in_contact.any(axis=1))[::3]
    feas, ratio, _ = W._lp_batch(fr, sel, 0.8)
    for k, t in enumerate(sel):
        f1, r1, _ = W._lp(fr, int(t), 0.8)
        assert f1 == feas[k]
        if f1:
            assert ratio[k] == pytest.approx(r1, rel=1e-6, abs=1e-9)


def test_standing_needs_a_small_fraction_of_the_effort(g1, clean) -> None:
    """Quiet standing on G1: the best force distribution needs ~0.14 x effort (the old heuristic split:
    0.62)."""
    rep = replay(g1, clean)
    cw = W.contact_wrench(g1, rep, replay_dynamics(g1, rep))
    assert (cw.status == W.FEASIBLE).all()
    assert cw.torque_ratio.max() < 0.2
    res = torque(cw, clean.dt, CheckConfig(), dof_names=g1.dof_names)
    assert res.passed and res.details["worst_joint"] in g1.dof_names
    assert balance(cw, clean.dt, CheckConfig()).passed


def test_airborne_is_judged_ballistic_and_torques_are_exact(g1, clean) -> None:
    """Lifted 0.5 m: no foot in contact, so no contact force: the joint torques are the inverse dynamics' own,
    and a clip hanging in the air (residual = its weight) is not ballistic."""
    up = clean.replace(root_pos_w=clean.root_pos_w + [0.0, 0.0, 0.5])
    rep = replay(g1, up, ReplayConfig(grounding=False))
    dyn = replay_dynamics(g1, rep)
    cw = W.contact_wrench(g1, rep, dyn)
    assert (cw.status == W.AIRBORNE).all() and cw.exact.all()
    dof = np.asarray(g1.dof_adr)
    np.testing.assert_allclose(cw.joint_torque, dyn.qfrc[:, dof])
    res = balance(cw, clean.dt, CheckConfig())
    assert not res.passed and res.value == 1.0 and "not ballistic" in res.reason


def test_unbalanced_lean_fails_balance_with_the_reason(g1, lean_replay) -> None:
    rep, dyn = lean_replay
    cw = W.contact_wrench(g1, rep, dyn)
    res = balance(cw, rep.dt, CheckConfig())
    assert not res.passed and res.details["max_zmp_outside_m"] > 0.0
    assert "without a feasible contact force" in res.reason


def test_torque_not_applicable_without_effort_limits(g1, clean) -> None:
    rep = replay(g1, clean)
    cw = W.contact_wrench(g1, rep, replay_dynamics(g1, rep))
    res = torque(dataclasses.replace(cw, effort=np.full(len(g1.dof_names), np.inf)), clean.dt, CheckConfig())
    assert res.passed is None and "not applicable" in res.reason
    assert res.to_json()["passed"] is None


def test_foot_wrench_rows_match_mj_jac_on_both_paths(g1, lean_replay) -> None:
    """The generalized force of a wrench [F; M about the origin] on a foot, from the replay's joint anchors
    and from anchors rebuilt from body poses, equals mj_jac's transpose applied to it (the foot's chain
    columns)."""
    rep, dyn = lean_replay
    rng = np.random.default_rng(3)
    rebuilt = dataclasses.replace(rep, joint_anchor_w=None, joint_axis_w=None)
    fast = W._frames(g1, rep, dyn, W.WrenchConfig()).feet
    slow = W._frames(g1, rebuilt, dyn, W.WrenchConfig()).feet
    d = mujoco.MjData(g1.model)
    jp, jr = np.zeros((3, g1.model.nv)), np.zeros((3, g1.model.nv))
    dof = np.asarray(g1.dof_adr)
    for foot, other in zip(fast, slow, strict=True):
        np.testing.assert_allclose(foot["rows"], other["rows"], atol=1e-9)
        for k in range(0, rep.num_frames, 17):
            f, m_o = rng.normal(size=3) * 50, rng.normal(size=3) * 5
            p = rep.body_pos_w[k, foot["body"]] + rng.normal(size=3) * 0.05
            d.qpos[:] = rep.qpos[k]
            mujoco.mj_kinematics(g1.model, d)
            mujoco.mj_comPos(g1.model, d)
            mujoco.mj_jac(g1.model, d, jp, jr, p, foot["body"])
            want = (jp.T @ f + jr.T @ (m_o - np.cross(p, f)))[dof][foot["cols"]]
            np.testing.assert_allclose(foot["rows"][k] @ np.r_[f, m_o], want, atol=1e-8)


def test_sole_points_of_a_box_foot_are_its_bottom_corners(g1) -> None:
    for geoms in g1.foot_geom_ids:
        pts = W.sole_points(g1.model, geoms)
        assert pts.shape == (4, 3)
        assert np.ptp(pts[:, 2]) < 1e-12


@pytest.fixture(scope="module")
def corrected_walk(tmp_path_factory):
    """A sample walk through the whole pipeline (network, contact fix, dynamics correction): planted and
    tilted feet, single and double support, feasible and infeasible frames."""

    tmp = tmp_path_factory.mktemp("walk")
    spec = SampleSpec("w", "walk", 3.0, speed=1.0, step_length=0.5, arm_swing=0.2)
    human = motion_from_arrays(sample_clips(50.0, specs=(spec,))["w"], source_path="w.npz", target_fps=50.0)
    proc = ClipProcessor("g1", PipelineConfig(), out_dir=tmp)
    motion, report, rep = proc.process(human, ClipJob(path=tmp / "w.npz", rel_dir="", title="w"), {}, {})
    return proc.robot, motion, report, rep


def test_fast_path_equals_the_lp_reference_on_a_pipeline_walk(corrected_walk) -> None:
    robot, _, _, rep = corrected_walk
    dyn = replay_dynamics(robot, rep)
    fast = W._contact_wrench(robot, rep, dyn, W.WrenchConfig())
    ref = W.contact_wrench_reference(robot, rep, dyn)
    assert (ref.status == W.FEASIBLE).sum() > 50 and (ref.status == W.INFEASIBLE).sum() > 5
    _agree(fast, ref)


def test_report_dynamics_block_on_a_corrected_walk(corrected_walk) -> None:
    """A pipeline report carries the correction's root shift and the torque ratio before and after it (the
    before value is the torque check run on the uncorrected motion); it survives the JSON round trip."""

    _, _, report, _ = corrected_walk
    dyn = report.dynamics
    assert dyn is not None and dyn["applied"]
    assert dyn["root_displacement_cm"]["max"] >= dyn["root_displacement_cm"]["mean"] > 0.0
    assert dyn["torque_ratio_after"] == pytest.approx(report.checks["torque"].value)
    assert isinstance(dyn["torque_ratio_before"], float) and dyn["torque_ratio_before"] > 0.0
    back = ClipReport.from_json(report.to_json())
    assert back.dynamics == report.to_json()["dynamics"]


def test_a_third_foot_never_skips_the_exact_computation(g1, lean_replay) -> None:
    """Two feet in contact of a robot with three: no two-foot split rule applies, so the LP decides (the same
    as the reference), never the inverse dynamics' own joint rows reported as a bound."""
    rep, dyn = lean_replay
    r3 = dataclasses.replace(g1, foot_geom_ids=tuple(g1.foot_geom_ids) + (g1.foot_geom_ids[0],),
                             foot_site_ids=tuple(g1.foot_site_ids) + (g1.foot_site_ids[0],))
    fc = np.asarray(rep.foot_contact_sim)

    def pad(a):
        return np.concatenate((a, a[:, :1]), axis=1)

    contact3 = np.concatenate((fc, np.zeros((fc.shape[0], 1), bool)), axis=1)
    rep3 = dataclasses.replace(rep, foot_contact_sim=contact3,
                               foot_pos_w=pad(rep.foot_pos_w), foot_floor_dist=pad(rep.foot_floor_dist))
    for mu in (0.8, 0.05):
        cfg = W.WrenchConfig(mu=mu)
        _agree(W._contact_wrench(r3, rep3, dyn, cfg), W.contact_wrench_reference(r3, rep3, dyn, cfg))


def test_balance_names_an_infeasible_frame_and_the_cause(g1, lean_replay) -> None:
    rep, dyn = lean_replay
    cw = W.contact_wrench(g1, rep, dyn)
    res = balance(cw, rep.dt, CheckConfig())
    assert cw.status[res.worst_frame] == W.INFEASIBLE
    assert "with the ZMP outside the support" in res.reason and "beyond friction or yaw" in res.reason


def test_a_broken_root_wrench_is_not_feasible(g1, clean) -> None:
    rep = replay(g1, clean)
    dyn = replay_dynamics(g1, rep)
    force = np.array(dyn.root_force_w)
    force[10] = np.nan
    bad = dataclasses.replace(dyn, root_force_w=force)
    cw = W._contact_wrench(g1, rep, bad, W.WrenchConfig())
    assert cw.status[10] == W.INFEASIBLE and (cw.status[np.arange(len(force)) != 10] == W.FEASIBLE).all()


def test_the_shared_results_are_read_only(g1, clean) -> None:
    rep = replay(g1, clean)
    dyn = replay_dynamics(g1, rep)
    cw = W.contact_wrench(g1, rep, dyn)
    assert W.contact_wrench(g1, rep, dyn) is cw
    for arr in (dyn.root_torque_w, dyn.qvel, cw.joint_torque, cw.status):
        with pytest.raises(ValueError):
            arr[0] = 0
