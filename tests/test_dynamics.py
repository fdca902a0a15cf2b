"""Inverse dynamics: qvel conventions vs mj_differentiatePos, RNE path vs mj_inverse, static standing, CoP."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _replay_fixtures import clean_motion
from scipy.spatial import ConvexHull

from gbc_mj.sim.contacts import support_signed_distance
from gbc_mj.sim.dynamics import centre_of_pressure, inverse_dynamics, inverse_qfrc, qvel_from_qpos
from gbc_mj.sim.replay import ReplayConfig, replay
from gbc_mj.transforms import quat_mul, rotvec_to_quat


def _tumbling(g1, frames=80, dt=0.01):
    rng = np.random.default_rng(1)
    t = np.arange(frames) * dt
    q = np.tile(g1.default_qpos, (frames, 1))
    q[:, :3] += np.c_[0.3 * t, 0.1 * np.sin(3 * t), 0.05 * t ** 2]
    rv = np.c_[0.8 * t, 0.4 * np.sin(2 * t), 1.5 * t]
    q[:, 3:7] = quat_mul(np.broadcast_to(g1.default_qpos[3:7], (frames, 4)), rotvec_to_quat(rv))
    w = rng.normal(size=len(g1.dof_names))
    q[:, g1.qpos_adr] += 0.3 * np.sin(np.outer(t, 2 + w))
    return q, dt


def test_qvel_matches_mj_differentiate_pos(g1):
    q, dt = _tumbling(g1)
    v = qvel_from_qpos(g1.model, q, dt)
    ref = np.zeros(g1.model.nv)
    for t in range(1, q.shape[0] - 1):
        mujoco.mj_differentiatePos(g1.model, ref, 2 * dt, q[t - 1], q[t + 1])
        # same central scheme; the free joint's body-frame ω differs by the half-step frame change only
        np.testing.assert_allclose(v[t], ref, atol=2e-3 * max(1.0, np.abs(ref).max()))
    mujoco.mj_differentiatePos(g1.model, ref, dt, q[0], q[1])
    np.testing.assert_allclose(v[0, :3], ref[:3], atol=1e-12)  # linear part: exact, world frame
    np.testing.assert_allclose(v[0, 6:], ref[6:], atol=1e-12)


def test_constant_body_spin_is_exact(g1):
    dt, frames = 0.02, 30
    w_b = np.array([0.3, -0.7, 1.1])
    q = np.tile(g1.default_qpos, (frames, 1))
    q[:, 3:7] = quat_mul(np.broadcast_to(g1.default_qpos[3:7], (frames, 4)),
                         rotvec_to_quat(np.outer(np.arange(frames) * dt, w_b)))
    v = qvel_from_qpos(g1.model, q, dt)
    np.testing.assert_allclose(v[:, 3:6], np.broadcast_to(w_b, (frames, 3)), atol=1e-9)


def test_rne_fast_path_equals_mj_inverse(g1):
    q, dt = _tumbling(g1)
    m = clean_motion(g1, q.shape[0], dt)
    m = m.replace(root_pos_w=q[:, :3], root_quat_w=q[:, 3:7], joint_pos=q[:, g1.qpos_adr],
                  joint_pos_raw=q[:, g1.qpos_adr])
    res = replay(g1, m, ReplayConfig(grounding=False))
    dyn = inverse_dynamics(g1, res.qpos, dt, body_pos_w=res.body_pos_w, body_quat_w=res.body_quat_w)
    ref = inverse_qfrc(g1.model, res.qpos, dyn.qvel, dyn.qacc)
    np.testing.assert_allclose(res.qfrc_inverse, ref, atol=1e-8 * np.abs(ref).max())


def test_static_standing_residual_is_weight_and_cop_inside_feet(g1):
    m = clean_motion(g1, 60)
    static = m.replace(joint_pos=np.tile(g1.default_joint_pos, (60, 1)), joint_pos_raw=np.tile(g1.default_joint_pos,
                                                                                               (60, 1)))
    res = replay(g1, static)
    dyn = inverse_dynamics(g1, res.qpos, res.dt, body_pos_w=res.body_pos_w, body_quat_w=res.body_quat_w,
                           qfrc=res.qfrc_inverse)
    weight = g1.mass_kg * 9.81
    np.testing.assert_allclose(dyn.root_force_w, np.broadcast_to([0, 0, weight], (60, 3)), atol=1e-6 * weight)
    np.testing.assert_allclose(dyn.cop_w[:, :2], res.com_pos_w[:, :2], atol=1e-9)  # static: ZMP = CoM projection
    d = support_signed_distance(res.contact_pos_w[:, :2], res.contact_frame, dyn.cop_w[:, :2])
    assert np.all(d < -0.02)


def test_cop_of_a_pure_force():
    f = np.array([[0.0, 0.0, 100.0]])
    p = np.array([[0.3, -0.2, 1.0]])
    np.testing.assert_allclose(centre_of_pressure(f, np.zeros((1, 3)), p, 1.0), [[0.3, -0.2, 0.0]])
    tau = np.cross(np.array([0.1, 0.05, -1.0]), f[0])[None]  # the same force applied at (0.4, -0.15, 0)
    np.testing.assert_allclose(centre_of_pressure(f, tau, p, 1.0), [[0.4, -0.15, 0.0]], atol=1e-12)


def _hull_signed_distance(pts, q):
    if len(pts) < 3:
        return np.min(np.linalg.norm(pts - q, axis=1))
    hull = ConvexHull(pts)
    eq = hull.equations  # n·x + b <= 0 inside
    s = eq[:, :2] @ q + eq[:, 2]
    if s.max() <= 0:
        return s.max()
    best = np.inf
    for a, b in hull.simplices:  # outside: distance to the nearest edge
        pa, pb = pts[a], pts[b]
        u = np.clip(np.dot(q - pa, pb - pa) / np.dot(pb - pa, pb - pa), 0, 1)
        best = min(best, np.linalg.norm(q - (pa + u * (pb - pa))))
    return best


def test_support_distance_matches_convex_hull(rng):
    frames, pts, fr, qs = 60, [], [], rng.uniform(-0.6, 0.6, (60, 2))
    for t in range(frames):
        k = int(rng.integers(3, 12))
        pts.append(rng.uniform(-0.3, 0.3, (k, 2)))
        fr.append(np.full(k, t))
    got = support_signed_distance(np.concatenate(pts), np.concatenate(fr), qs)
    want = np.array([_hull_signed_distance(p, q) for p, q in zip(pts, qs, strict=True)])
    np.testing.assert_allclose(got, want, atol=1e-12)
    # degenerate supports: one point, and a segment (no inside)
    one = support_signed_distance(np.array([[0.0, 0.0]]), np.array([0]), np.array([[3.0, 4.0]]))
    seg = support_signed_distance(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([0, 0]),
                                  np.array([[2.0, 0.0]]))
    assert one[0] == pytest.approx(5.0) and seg[0] == pytest.approx(1.0)
    many = rng.uniform(-0.3, 0.3, (40, 2))  # > 16 points: reduced to extreme points, still the same hull
    got = support_signed_distance(many, np.zeros(40, int), qs[:1])
    assert got[0] == pytest.approx(_hull_signed_distance(many, qs[0]), abs=1e-3)
    assert np.isinf(support_signed_distance(np.zeros((0, 2)), np.zeros(0, int), qs)).all()


def test_support_distance_mixed_frames_match_convex_hull(rng):
    """Frames of different point counts in one call (grouped internally), points on hull edges, duplicates,
    collinear and single-point supports, and one frame > 16 points (extreme-point reduction for all frames)."""
    pts, fr, qs = [], [], []
    for t in range(40):
        k = int(rng.integers(1, 10))
        kind = t % 5
        if kind == 0:
            p = np.round(rng.uniform(-1, 1, (k + 3, 2)) * 2) / 2 + 3.0     # grid: collinear points on edges
        elif kind == 1:
            p = np.repeat(rng.uniform(-1, 1, (1, 2)), k, axis=0)             # one point, repeated
        elif kind == 2:
            p = np.outer(rng.uniform(-1, 1, k + 1), [0.6, -0.8])             # a segment
        else:
            p = rng.uniform(-0.3, 0.3, (k + 2, 2)) + rng.uniform(-5, 5, 2)
        pts.append(p)
        fr.append(np.full(p.shape[0], t))
        qs.append(p.mean(axis=0) + rng.normal(0, 0.3, 2))
    qs = np.array(qs)
    got = support_signed_distance(np.concatenate(pts), np.concatenate(fr), qs)
    for t, p in enumerate(pts):
        u = np.unique(p, axis=0)
        if len(u) >= 3 and np.linalg.matrix_rank(u - u[0]) == 2:
            want = _hull_signed_distance(u, qs[t])
        else:  # degenerate: distance to the segment between the extreme points
            a, b = u[np.argmin(u @ [0.6, -0.8])], u[np.argmax(u @ [0.6, -0.8])]
            d = b - a
            s = 0.0 if not d.any() else np.clip(np.dot(qs[t] - a, d) / np.dot(d, d), 0, 1)
            want = np.linalg.norm(qs[t] - (a + s * d))
        assert got[t] == pytest.approx(want, abs=1e-9), t
    big = np.concatenate(pts + [rng.uniform(-0.3, 0.3, (20, 2))])
    got_big = support_signed_distance(big, np.concatenate(fr + [np.full(20, 40)]), np.r_[qs, [[0.0, 0.0]]])
    assert np.isfinite(got_big).all() and got_big[40] < 0


def test_inverse_dynamics_memo_is_shared_and_invalidated_by_changes(g1):
    """The torque check and the recording share one inverse dynamics; changed inputs never hit the memo."""
    q, dt = _tumbling(g1, frames=40)
    m = clean_motion(g1, q.shape[0], dt).replace(root_pos_w=q[:, :3], root_quat_w=q[:, 3:7],
                                                  joint_pos=q[:, g1.qpos_adr], joint_pos_raw=q[:, g1.qpos_adr])
    res = replay(g1, m, ReplayConfig(grounding=False))

    def run(qpos, qfrc=res.qfrc_inverse):
        return inverse_dynamics(g1, qpos, dt, body_pos_w=res.body_pos_w, body_quat_w=res.body_quat_w, qfrc=qfrc)

    first = run(res.qpos)
    assert run(res.qpos) is first
    assert run(res.qpos, res.qfrc_inverse.copy()) is not first  # another forces array: another result
    qpos = res.qpos.copy()
    a = run(qpos)
    qpos[5, 2] += 0.01  # changed in place: recomputed, and not equal to the stale result
    b = run(qpos)
    assert b is not a
    assert not np.array_equal(a.qvel, b.qvel)
