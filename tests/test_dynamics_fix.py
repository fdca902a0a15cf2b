"""Dynamics correction (gbc_mj.sim.dynamics_fix): ZMP into the support polygon by a root shift, feet held."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest
from _replay_fixtures import clean_motion

from gbc_mj.config import PipelineConfig, load_pipeline_config
from gbc_mj.errors import ConfigError
from gbc_mj.post.contact_fix import ContactFixConfig, leg_chains, sole_world, solve_leg_restart
from gbc_mj.sim import dynamics_fix as dfx
from gbc_mj.sim.dynamics import centre_of_pressure, inverse_qfrc, qacc_from_qvel, qvel_from_qpos
from gbc_mj.sim.dynamics_fix import DynamicsFixConfig, correct_dynamics, multibody_zmp
from gbc_mj.sim.wrench import cwc_violation
from gbc_mj.transforms import quat_rotate, quat_to_mat
from gbc_mj.types import RobotMotion


def _feet(robot, motion: RobotMotion) -> list[tuple[np.ndarray, np.ndarray]]:
    rr = quat_to_mat(motion.root_quat_w)
    return [ch.fk(motion.root_pos_w, rr, motion.joint_pos)[:2] for ch in leg_chains(robot)]


def _grounded(robot, motion: RobotMotion) -> RobotMotion:
    """The clip with its lowest sole point on z = 0 (the contact fix's output has its stance soles there)."""
    low = min(float(sole_world(p, r, ch.sole_pts)[..., 2].min())
              for ch, (p, r) in zip(leg_chains(robot), _feet(robot, motion), strict=True))
    return motion.replace(root_pos_w=motion.root_pos_w - [0.0, 0.0, low])


def _shifted(robot, motion: RobotMotion, d: np.ndarray) -> RobotMotion:
    """The root moved by ``d`` (3,) [m] with both feet held (legs re-solved)."""
    root = motion.root_pos_w + d
    rr = quat_to_mat(motion.root_quat_w)
    q = np.array(motion.joint_pos)
    lims = np.asarray(robot.joint_limits)
    for ch, (p, r) in zip(leg_chains(robot), _feet(robot, motion), strict=True):
        q = solve_leg_restart(ch, (root, rr), q, (p, r), lim=lims, cfg=ContactFixConfig(),
                              q_bent=np.asarray(robot.default_joint_pos))
    return motion.replace(root_pos_w=root, joint_pos=q)


@pytest.fixture(scope="module")
def standing(g1) -> RobotMotion:
    """Both feet flat on the floor, gentle upper-body sway: the ZMP well inside the two-foot polygon."""
    return _grounded(g1, clean_motion(g1, 200))


@pytest.fixture(scope="module")
def leaning(g1, standing) -> RobotMotion:
    """Standing, torso pitched forward 0.5 rad, arms forward, hips 8 cm ahead of the ankles: the ZMP ~3 cm
    past the toes in every frame."""
    names = list(g1.dof_names)
    jp = np.array(standing.joint_pos)
    jp[:, names.index("waist_pitch_joint")] = 0.5
    jp[:, names.index("left_shoulder_pitch_joint")] = -1.2
    jp[:, names.index("right_shoulder_pitch_joint")] = -1.2
    jp = np.clip(jp, g1.joint_limits[:, 0], g1.joint_limits[:, 1])
    return _shifted(g1, standing.replace(joint_pos=jp), np.array([0.08, 0.0, 0.0]))


def _outside(robot, motion: RobotMotion, cfg: DynamicsFixConfig) -> np.ndarray:
    """Signed distance (T,) [m] of the multibody ZMP to the support polygon (> 0 outside)."""
    chains = leg_chains(robot)
    _, sp = dfx.planted_feet(chains, _feet(robot, motion), motion.dt, cfg)
    return dfx.support_distance(sp, np.nan_to_num(multibody_zmp(robot, motion)))


def test_leg_frames_match_mujoco(g1, rng):
    """The per-body leg FK (CoMs, inertial frames) equals mj_kinematics' xipos / ximat."""
    t = 7
    lims = np.asarray(g1.joint_limits)
    q = rng.uniform(lims[:, 0], lims[:, 1], size=(t, lims.shape[0]))
    root = rng.normal(size=(t, 3))
    quat = rng.normal(size=(t, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    qpos = np.asarray(g1.qpos_from(root, quat, q))
    pos, mat = dfx._body_frames(g1.model, qpos)
    d = mujoco.MjData(g1.model)
    mujoco.mj_kinematics(g1.model, (d.qpos.__setitem__(slice(None), qpos[3]), d)[1])
    assert np.allclose(pos[3], d.xipos[1:], atol=1e-12)
    assert np.allclose(mat[3], d.ximat[1:].reshape(-1, 3, 3), atol=1e-12)
    bd = dfx._bodies(g1)
    for ch, ids in zip(leg_chains(g1), bd.legs, strict=True):
        lp, lm = dfx._leg_frames(ch, bd, ids, root, quat_to_mat(quat), q=q)
        assert np.allclose(lp, pos[:, ids], atol=1e-10)
        assert np.allclose(lm, mat[:, ids], atol=1e-10)


def test_multibody_zmp_matches_inverse_dynamics(g1, leaning):
    """The stage's ZMP is the centre of pressure of mj_inverse's root wrench (finite-difference qvel/qacc),
    the checks' own; Newton-Euler on the body trajectories (the legs' model) agrees within 3 mm on a smooth
    clip."""
    m = leaning
    qpos = np.asarray(g1.qpos_from(m.root_pos_w, m.root_quat_w, m.joint_pos))
    qvel = qvel_from_qpos(g1.model, qpos, m.dt)
    qfrc = inverse_qfrc(g1.model, qpos, qvel, qacc_from_qvel(qvel, m.dt))
    cop = centre_of_pressure(qfrc[:, :3], quat_rotate(m.root_quat_w, qfrc[:, 3:6]), m.root_pos_w, 1.0)
    assert np.allclose(multibody_zmp(g1, m), cop[:, :2], atol=1e-9)
    inner = slice(3, -3)  # the one-sided end differences differ in kind
    assert np.abs(dfx.newton_euler_zmp(g1, m)[inner] - cop[inner, :2]).max() < 3e-3


def test_clean_clip_unchanged(g1, standing):
    out = correct_dynamics(g1, standing)
    info = out.meta["dynamics_fix"]
    assert info["applied"] is False and info["zmp_outside_fraction_before"] == 0.0
    assert np.array_equal(out.joint_pos, standing.joint_pos)
    assert np.array_equal(out.root_pos_w, standing.root_pos_w)
    json.dumps(info)


def test_leaning_clip_corrected(g1, leaning):
    cfg = DynamicsFixConfig()
    before = _outside(g1, leaning, cfg)
    assert (before > 0.01).all()  # the fixture: ZMP past the toes everywhere
    out = correct_dynamics(g1, leaning, cfg)
    info = out.meta["dynamics_fix"]
    after = _outside(g1, out, cfg)
    assert info["converged"] and info["zmp_outside_fraction_after"] == 0.0
    # inside by the margin where constrained: all but the two frames at each end (one-sided differences)
    assert after[2:-2].max() <= -cfg.zmp_margin_m + cfg.tol_m and after.max() < 0
    assert 2.0 < info["shift_max_cm"] <= cfg.max_shift_m * 100
    # feet held: every foot pose as before (sub-mm), soles flat on the floor, nothing below it
    for (p0, r0), (p1, r1) in zip(_feet(g1, leaning), _feet(g1, out), strict=True):
        assert np.abs(p1 - p0).max() < 5e-4
        assert np.abs(r1 - r0).max() < 5e-3
    for ch, (p, r) in zip(leg_chains(g1), _feet(g1, out), strict=True):
        assert sole_world(p, r, ch.sole_pts)[..., 2].min() > -1e-3
    # upper body, orientation and timing untouched; legs inside their limits; mostly horizontal
    legs = np.concatenate([c.cols for c in leg_chains(g1)])
    other = np.setdiff1d(np.arange(len(g1.dof_names)), legs)
    assert np.array_equal(out.joint_pos[:, other], leaning.joint_pos[:, other])
    assert np.array_equal(out.root_quat_w, leaning.root_quat_w) and out.dt == leaning.dt
    lims = np.asarray(g1.joint_limits)
    assert (out.joint_pos >= lims[:, 0] - 1e-12).all() and (out.joint_pos <= lims[:, 1] + 1e-12).all()
    shift = out.root_pos_w - leaning.root_pos_w
    assert np.abs(shift[:, 2]).max() < 0.5 * np.linalg.norm(shift[:, :2], axis=1).max()
    assert shift[:, 0].mean() < -0.02  # backwards: the ZMP was past the toes


def test_shift_bound(g1, leaning):
    cfg = DynamicsFixConfig(max_shift_m=0.01)
    info = correct_dynamics(g1, leaning, cfg).meta["dynamics_fix"]
    assert info["shift_max_cm"] <= 1.0 + 1e-9
    assert info["needed_shift_max_cm"] > 2.0 and not info["converged"]
    assert info["zmp_outside_max_m_after"] < info["zmp_outside_max_m_before"]  # the bounded part still helps


def test_disabled_is_identity(g1, leaning):
    out = correct_dynamics(g1, leaning, DynamicsFixConfig(enabled=False))
    assert np.array_equal(out.joint_pos, leaning.joint_pos)
    assert np.array_equal(out.root_pos_w, leaning.root_pos_w)


def test_upper_body_shift_is_exact(g1, leaning, rng):
    """The Newton-Euler sums of a rigidly translated body set = the closed form of _shift_upper."""
    m = leaning
    bd = dfx._bodies(g1)
    qpos = np.asarray(g1.qpos_from(m.root_pos_w, m.root_quat_w, m.joint_pos))
    pos, mat = dfx._body_frames(g1.model, qpos)
    u = bd.upper
    d = np.cumsum(rng.normal(scale=1e-3, size=(m.num_frames, 3)), axis=0)
    s0 = dfx._ne_sums(bd.mass[u], bd.inertia[u], pos[:, u], mat[:, u], dt=m.dt, g=bd.gravity)
    s1 = dfx._ne_sums(bd.mass[u], bd.inertia[u], pos[:, u] + d[:, None], mat[:, u], dt=m.dt,
                      g=bd.gravity)
    m_u = float(bd.mass[u].sum())
    c_u = (pos[:, u] * bd.mass[u, None]).sum(1) / m_u
    cdd = dfx._wide_acc(c_u, m.dt)
    shifted = s0 + dfx._shift_upper(m_u, c_u, cdd, d, dt=m.dt, g=bd.gravity)
    assert np.allclose(shifted, s1, rtol=1e-9, atol=1e-6)


def test_linear_model_predicts_multibody_zmp(g1, standing):
    """The QP's cart-table map a·δ − b·δ̈ (κ for the legs) predicts the multibody ZMP change of a smooth root
    shift with the feet held to within 15 %."""
    t = standing.num_frames
    ts = np.arange(t) * standing.dt
    d = np.zeros((t, 3))
    d[:, 0] = 0.02 * np.sin(2 * np.pi * 0.8 * ts)
    moved = _shifted(g1, standing, d)
    dz = multibody_zmp(g1, moved) - multibody_zmp(g1, standing)
    bd = dfx._bodies(g1)
    qpos = np.asarray(g1.qpos_from(standing.root_pos_w, standing.root_quat_w, standing.joint_pos))
    pos, mat = dfx._body_frames(g1.model, qpos)
    u = bd.upper
    m_u = float(bd.mass[u].sum())
    c_u = (pos[:, u] * bd.mass[u, None]).sum(1) / m_u
    fz = dfx._ne_sums(bd.mass, bd.inertia, pos, mat, dt=standing.dt, g=bd.gravity)[:, 0]
    a = bd.kappa * m_u * (dfx._wide_acc(c_u, standing.dt)[:, 2] + bd.gravity) / fz
    b = bd.kappa * m_u * c_u[:, 2] / fz
    pred = a * d[:, 0] - b * dfx._wide_acc(d[:, 0], standing.dt)
    inner = slice(5, -5)
    assert np.abs(dz[inner, 0] - pred[inner]).max() < 0.15 * np.abs(pred[inner]).max()


def test_band_of_matches_operator():
    t, dt = 23, 0.02
    band = dfx._band_of(lambda e: dfx._wide_acc(e, dt), t, 2)
    x = np.random.default_rng(1).normal(size=(t, 2))
    assert np.allclose(dfx._apply_stencil(band, x), dfx._wide_acc(x, dt), atol=1e-9)


def test_regulariser_band_matches_dense():
    """The banded regulariser (matrix-free probes) = the dense |δ|² + τ_v²|D1δ|² + τ_a⁴|D2δ|² + flight
    rows."""
    t, dt = 40, 0.02
    air = np.zeros(t, dtype=bool)
    air[10:16] = True
    cfg = DynamicsFixConfig()
    eye = np.eye(t)
    d1, d2 = np.diff(eye, axis=0) / dt, np.diff(eye, 2, axis=0) / dt ** 2
    dw = np.stack([dfx._wide_acc(eye[:, j], dt) for j in range(t)], axis=1)
    wv = np.full(t - 1, cfg.vel_time_s ** 2)
    wv[:1] = wv[-1:] = cfg.vel_time_s ** 2 * cfg.flight_weight  # the shift starts and ends at rest
    dense = (eye + d1.T @ (wv[:, None] * d1) + cfg.acc_time_s ** 4 * d2.T @ d2
             + cfg.flight_weight * cfg.acc_time_s ** 4 * dw[air].T @ dw[air])
    band = dfx._regulariser_band(t, dt, air, cfg)
    for o in range(-4, 5):
        rows = np.arange(max(0, -o), min(t, t - o))
        assert np.allclose(band[rows, 4 + o], dense[rows, rows + o], rtol=1e-12, atol=1e-9)


def _toy_qp() -> tuple[int, DynamicsFixConfig, np.ndarray, np.ndarray]:
    """120 frames at 50 Hz: the default regulariser's band and a cart-table stencil (a = 0.7, b = 0.05 s²)."""
    t, dt = 120, 0.02
    cfg = DynamicsFixConfig()
    band = dfx._regulariser_band(t, dt, np.zeros(t, dtype=bool), cfg)
    stencil = -0.05 * dfx._band_of(lambda e: dfx._wide_acc(e, dt), t, 2)
    stencil[:, 2] += 0.7
    return t, cfg, band, stencil


def test_solve_shift_satisfies_constraints(rng):
    """The banded active-set QP puts every constrained ZMP inside its half-planes (up to the hinge's
    stiffness)."""
    t, cfg, band, stencil = _toy_qp()
    offset = np.column_stack((0.05 * np.sin(np.arange(t) * 0.2), 0.03 * np.cos(np.arange(t) * 0.1)))
    frame = np.repeat(np.arange(t), 4)  # the box |x| <= 0.02, |y| <= 0.01 in every frame
    normal = np.tile([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], (t, 1))
    h = np.tile([0.02, 0.02, 0.01, 0.01], t)
    delta, _ = dfx._solve_shift(band, stencil, (frame, normal, h), offset=offset, cfg=cfg, active=None)
    zmp = offset + dfx._apply_stencil(stencil, delta)
    assert (np.abs(zmp[:, 0]) <= 0.02 + 1e-4).all() and (np.abs(zmp[:, 1]) <= 0.01 + 1e-4).all()
    assert np.abs(delta).max() < 0.1


def _kkt_gradient(band, stencil, rows, offset, delta, *, w):
    """Gradient of Σ δᵀ·reg·δ + w Σ max(0, n·(offset + Sδ) − h)² at δ (T, 2)."""
    frame, normal, h = rows
    t = delta.shape[0]
    z = offset + dfx._apply_stencil(stencil, delta)
    v = np.maximum((normal * z[frame]).sum(1) - h, 0.0)
    per_frame = np.zeros((t, 2))
    np.add.at(per_frame, frame, (2 * w * v)[:, None] * normal)
    s_t = np.zeros((t, 2))  # Sᵀ applied to the per-frame ZMP gradient
    for o in range(-2, 3):
        lo, hi = max(0, -o), min(t, t - o)
        s_t[lo + o:hi + o] += stencil[lo:hi, 2 + o, None] * per_frame[lo:hi]
    return 2 * dfx._band_apply(band, delta) + s_t


def test_solve_shift_reaches_the_minimiser_with_opposing_rows():
    """Rows on opposite sides of one frame (a yaw diamond inside a box): the Newton iterations end at the
    objective's minimiser (zero gradient), and every row holds to the hinge's stiffness. Rows that could only
    join the active set, as before, pulled the ZMP onto both sides of the diamond at once."""
    t, cfg, band, stencil = _toy_qp()
    # the input ZMP sweeps across the box and out of it, as a walk's does over its stance foot
    offset = np.column_stack((0.12 * np.sin(np.arange(t) * 0.15), 0.04 * np.cos(np.arange(t) * 0.15)))
    r2 = 1.0 / np.sqrt(2.0)
    box = [([1.0, 0.0], 0.10), ([-1.0, 0.0], 0.06), ([0.0, 1.0], 0.035), ([0.0, -1.0], 0.035)]
    diamond = [([r2 * a, r2 * b], r2 * 0.09) for a in (1.0, -1.0) for b in (1.0, -1.0)]
    frame = np.repeat(np.arange(t), len(box) + len(diamond))
    normal = np.tile([n for n, _ in box + diamond], (t, 1))
    h = np.tile([c for _, c in box + diamond], t)
    delta, active = dfx._solve_shift(band, stencil, (frame, normal, h), offset=offset, cfg=cfg, active=None)
    grad = _kkt_gradient(band, stencil, (frame, normal, h), offset, delta, w=cfg.zmp_weight)
    assert np.abs(grad).max() < 1e-6 * max(1.0, np.abs(2 * dfx._band_apply(band, delta)).max())
    z = offset + dfx._apply_stencil(stencil, delta)
    assert ((normal * z[frame]).sum(1) - h).max() < 2e-3  # the squared hinge's give at w = 1e4
    assert np.array_equal(active, (normal * z[frame]).sum(1) > h)


def test_yaw_rows_are_the_cone_of_the_stance_sole(g1, standing, rng):
    """Single support on a flat sole: a ZMP inside the sole satisfies every yaw row exactly where the
    closed-form contact wrench cone of the sole's rectangle holds the wrench (friction within the pyramid)."""
    clip = dfx._clip(g1, standing, DynamicsFixConfig())
    t = standing.num_frames
    planted = np.zeros_like(clip.planted)
    planted[:, 0] = True  # single support on the left foot
    clip = dataclasses.replace(clip, planted=planted)
    ch, (p, r) = clip.chains[0], clip.feet[0]
    sole = sole_world(p, r, ch.sole_pts)
    ax = r[:, :2, 0] / np.linalg.norm(r[:, :2, 0], axis=1)[:, None]
    ay = np.stack((-ax[:, 1], ax[:, 0]), axis=1)
    on = sole[..., 2] <= 0.01
    assert (on.sum(1) == 4).all()
    u = np.where(on, (sole[..., :2] * ax[:, None]).sum(-1), np.nan)
    v = np.where(on, (sole[..., :2] * ay[:, None]).sum(-1), np.nan)
    hx, hy = 0.5 * (np.nanmax(u, 1) - np.nanmin(u, 1)), 0.5 * (np.nanmax(v, 1) - np.nanmin(v, 1))
    centre = 0.5 * ((np.nanmax(u, 1) + np.nanmin(u, 1))[:, None] * ax + (np.nanmax(v, 1) + np.nanmin(v, 1))[:, None]
                    * ay)
    mu, fz = 0.8, 340.0
    # a wrench per frame: force F at a ZMP z inside the sole plus a free yaw moment
    lu, lv = rng.uniform(-0.95, 0.95, t) * hx, rng.uniform(-0.95, 0.95, t) * hy
    zmp = centre + lu[:, None] * ax + lv[:, None] * ay
    f_loc = np.column_stack((rng.uniform(-0.5, 0.5, t) * mu * fz, rng.uniform(-0.5, 0.5, t) * mu * fz,
                             np.full(t, fz)))
    force = np.column_stack((f_loc[:, 0, None] * ax + f_loc[:, 1, None] * ay, f_loc[:, 2]))
    yaw = rng.uniform(-1.0, 1.0, t) * mu * (hx + hy) * fz
    z3 = np.column_stack((zmp, np.zeros(t)))
    moment = np.cross(z3, force) + np.column_stack((np.zeros((t, 2)), yaw))
    f, n, h = dfx.yaw_rows(clip, np.ones(t, dtype=bool), mu=mu, margin=0.0, height_m=0.01, force=force,
                           moment=moment)
    assert np.array_equal(np.bincount(f, minlength=t), np.full(t, 8))
    worst = np.full(t, -np.inf)
    np.maximum.at(worst, f, (n * zmp[f]).sum(1) - h)
    # the oracle: the moment about the rectangle's centre in its frame, and the cone's rows
    c3 = np.column_stack((centre, np.zeros(t)))
    m_c = np.cross(z3 - c3, force) + np.column_stack((np.zeros((t, 2)), yaw))
    tau_loc = np.column_stack(((m_c[:, :2] * ax).sum(1), (m_c[:, :2] * ay).sum(1), m_c[:, 2]))
    inside = cwc_violation(f_loc, tau_loc, hx, hy, mu) <= 1e-9
    assert 0.2 < inside.mean() < 0.8  # both outcomes are exercised
    assert np.array_equal(worst <= 1e-12, inside)


def test_double_rows_are_the_hull_of_the_ankle_bands(g1, standing):
    """Double support: the hull of both soles with each foot's floor points moved into its ankle pitch band
    |u − u_ankle| <= frac·τ/F_z. An effort without bound gives the soles' own hull; a small one the hull of
    the two bands, which every row then holds inside the soles' hull."""
    cfg = DynamicsFixConfig()
    clip = dfx._with_legs(dfx._clip(g1, standing, cfg))
    legs = dfx._Legs(clip)
    t = standing.num_frames
    feet = dfx._double_feet(clip, legs, np.ones(t, dtype=bool), cfg)
    assert feet is not None and feet.frames.size == t and all(np.isfinite(e) for e in feet.effort)
    fz = np.full(t, 340.0)
    xy = [pts[np.nonzero(on)] for pts, on in zip(feet.pts, feet.on, strict=True)]  # the soles' own hull
    fr = [feet.frames[np.nonzero(on)[0]] for on in feet.on]
    full = dfx._half_planes(dfx.support_polygons(np.concatenate(xy), np.concatenate(fr), t), 0.0)
    free = dataclasses.replace(feet, effort=(np.inf, np.inf))
    got = dfx._double_rows(free, fz, frac=1.0, margin=0.0, t=t)
    for a, b in zip(got, full, strict=True):
        assert np.allclose(a, b)
    # 35 N·m at 340 N and frac 0.8: each foot's band is ±8.2 cm about its ankle, narrower than G1's sole
    # (-6.5 .. +13.5 cm): the hull loses the toes and keeps the heels
    f, n, h = dfx._double_rows(feet, fz, frac=0.8, margin=0.0, t=t)
    for i, (pts, on, ax, a_u, tau) in enumerate(zip(feet.pts, feet.on, feet.ax, feet.ankle_u, feet.effort,
                                                   strict=True)):
        u = (pts * ax[:, None]).sum(-1)
        toe = np.where(on, u, -np.inf).max(1)
        assert (toe - a_u > 0.8 * tau / 340.0).all(), i  # the toes are beyond the band
        # the toe corners violate the rows, the ankle points hold them
        k = np.where(on, u, -np.inf).argmax(1)
        toe_xy = pts[np.arange(t), k]
        worst = np.full(t, -np.inf)
        np.maximum.at(worst, f, (n * toe_xy[f]).sum(1) - h)
        assert (worst > 1e-3).all()


def test_ankle_rows_bound_the_single_support_zmp(g1, standing):
    """Opt-in ankle rows: one foot down, the rows say F_z·|n·(z − a)| <= frac·effort about its ankle
    hinges."""
    cfg = DynamicsFixConfig(ankle_limits=True)
    clip = dfx._with_legs(dfx._clip(g1, standing, cfg))
    planted = np.zeros_like(clip.planted)
    planted[:, 0] = True  # pretend the right foot is up: single support on the left
    clip = dataclasses.replace(clip, planted=planted)
    legs = dfx._Legs(clip)
    frames, normal, c, tau = dfx._ankle_rows(clip, legs, np.ones(standing.num_frames, dtype=bool), cfg)
    assert frames.size and np.allclose(np.linalg.norm(normal, axis=1), 1.0)
    eff = np.asarray(g1.effort_limits)
    ankle_cols = [col for col, a, _ in legs.hinges[0] if np.median(a[:, 2]) < cfg.ankle_height_m]
    assert ankle_cols and np.isclose(tau.max(), cfg.ankle_effort_frac * eff[ankle_cols].max())
    assert dfx._ankle_rows(clip, legs, np.ones(standing.num_frames, dtype=bool),
                           DynamicsFixConfig(ankle_height_m=-1.0))[0].size == 0


def test_config_from_toml(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[dynamics_fix]\nzmp_margin_m = 0.02\nenabled = false\n")
    cfg = load_pipeline_config(path)
    assert cfg.dynamics_fix == DynamicsFixConfig(zmp_margin_m=0.02, enabled=False)
    assert cfg.hash() != PipelineConfig().hash()
    assert dataclasses.asdict(PipelineConfig())["dynamics_fix"]["enabled"] is True


@pytest.mark.parametrize("kwargs, match", [
    ({"iterations": 0}, "iterations"), ({"zmp_margin_m": -1.0}, "margin"),
    ({"max_shift_m": 0.0}, "max_shift_m"), ({"acc_time_s": -1.0}, "acc_time"), ({"hold_sole_m": 0.0}, "hold_sole_m")])
def test_config_validation(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        DynamicsFixConfig(**kwargs)
