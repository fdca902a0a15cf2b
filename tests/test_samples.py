"""Built-in procedural sample clips: layout, determinism, ground contact without sliding, plausible ranges."""

from __future__ import annotations

import numpy as np
import pytest

from gbc_mj._sample_planner import GRAVITY, plan_com_xy, second_difference, segment_com, zmp_xy
from gbc_mj.human.fk import human_fk
from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.load.amass import load_amass
from gbc_mj.samples import _HEEL_BACK, DEFAULT_SPECS, SampleSpec, sample_clips, varied_specs, write_samples
from gbc_mj.transforms import quat_rotate

FPS = 60.0  # lower than the default 120 Hz to keep the test fast; the planner is rate-independent


@pytest.fixture(scope="module")
def clips():
    return sample_clips(FPS)


def _sole_points(v):
    """FK on the built-in skeleton -> heel and ball-of-foot floor points (T, 2 feet, 2 points, 3)."""
    sk = builtin_skeleton()
    r = sk.rest_joints_smpl
    p = v["poses"]
    t = p.shape[0]
    pos, q = human_fk(p[:, :3], p[:, 3:66].reshape(t, 21, 3), v["trans"], sk)
    ah = r[7, 1] - sk.floor_y
    out = np.zeros((t, 2, 2, 3))
    for f in (0, 1):
        a, g = pos[:, 7 + f], q[:, 7 + f]
        out[:, f, 0] = a + quat_rotate(g, np.array([0.0, -ah, -_HEEL_BACK]))
        out[:, f, 1] = a + quat_rotate(g, r[10 + f] - r[7 + f] - [0.0, r[10, 1] - sk.floor_y, 0.0])
    return pos, out


def test_layout_and_determinism(clips):
    names = [s.name for s in DEFAULT_SPECS]
    assert list(clips) == names and 10 <= len(names) <= 15
    total = 0.0
    for v in clips.values():
        t = v["poses"].shape[0]
        assert v["poses"].shape == (t, 156) and v["poses"].dtype == np.float64
        assert v["trans"].shape == (t, 3) and v["betas"].shape == (16,)
        assert float(v["mocap_framerate"]) == FPS and str(v["gender"]) == "neutral"
        assert np.isfinite(v["poses"]).all() and np.isfinite(v["trans"]).all()
        total += (t - 1) / FPS
    assert total < 60.0
    again = sample_clips(FPS)
    for k in clips:
        np.testing.assert_array_equal(clips[k]["poses"], again[k]["poses"])
    other = sample_clips(FPS, seed=1)
    assert not np.allclose(other["walk"]["trans"], clips["walk"]["trans"])


def test_feet_grounded_and_not_sliding(clips):
    for name, v in clips.items():
        pos, sole = _sole_points(v)
        low = sole[..., 2].min(axis=2)  # (T, 2) lowest sole point per foot
        assert low.min() == pytest.approx(0.0, abs=2e-3), name  # feet reach the floor, never sink
        # While a sole point is on the floor it does not slide (touch-down/lift-off frames excluded by 1 mm).
        step = np.linalg.norm(np.diff(sole[..., :2], axis=0), axis=-1) * FPS
        speed = np.minimum(np.concatenate((step[:1], step)), np.concatenate((step, step[-1:])))
        on = sole[..., 2] < 1e-3
        assert (speed[on].max() if on.any() else 0.0) < 0.05, name
        flight = (low > 0.01).all(axis=1)
        if name.startswith(("jog", "jump")):
            assert flight.any(), name
        else:
            assert not flight.any(), name
        assert 0.5 < pos[:, 0, 2].min() and pos[:, 0, 2].max() < 1.3, name


def test_plausible_joint_ranges(clips):
    for name, v in clips.items():
        aa = v["poses"][:, :66].reshape(-1, 22, 3)
        knee = aa[:, [4, 5], 0]  # knees flex about +x only
        assert knee.min() > -1e-6 and knee.max() < 2.4, name
        assert np.abs(aa[:, [4, 5], 1:]).max() < 1e-6, name
        assert np.linalg.norm(aa[:, 1:], axis=-1).max() < np.pi, name
    walk = clips["walk"]["trans"]
    assert 4.0 < np.linalg.norm(walk[-1, :2] - walk[0, :2]) < 7.0


def test_write_samples_roundtrip(tmp_path):
    specs = (SampleSpec("w", "walk", 2.0, speed=1.0, step_length=0.5), DEFAULT_SPECS[0])
    paths = write_samples(tmp_path, fps=FPS, specs=specs)
    assert [p.name for p in paths] == ["w_poses.npz", "stand_poses.npz"]
    m = load_amass(paths[0], target_fps=None)
    assert m.num_frames == int(2.0 * FPS) + 1 and m.gender == "neutral" and m.source_fps == FPS
    assert not list(tmp_path.glob(".*tmp"))
    v = varied_specs(4, seed=3)
    assert len({s.name for s in v}) == 4 and v == varied_specs(4, seed=3)


_FOOT_HALF_WIDTH = 0.045  # half the width of the sole [m] (Winter: foot breadth 0.055H)
_TOE_TIP = 0.05  # toe tip ahead of the toe-base joint [m]


def _contact_soles(v):
    """Sole corner points (T, 2 feet, 6, 3) — heel, ball and toe tip, each +-half width — and their FK pose."""
    sk = builtin_skeleton()
    r = sk.rest_joints_smpl
    p = v["poses"]
    t = p.shape[0]
    pos, q = human_fk(p[:, :3], p[:, 3:66].reshape(t, 21, 3), v["trans"], sk)
    ah, th = r[7, 1] - sk.floor_y, r[10, 1] - sk.floor_y
    pts = np.zeros((t, 2, 6, 3))
    for f in (0, 1):
        for i, lat in enumerate((_FOOT_HALF_WIDTH, -_FOOT_HALF_WIDTH)):
            pts[:, f, i] = pos[:, 7 + f] + quat_rotate(q[:, 7 + f], np.array([lat, -ah, -_HEEL_BACK]))
            pts[:, f, 2 + i] = pos[:, 10 + f] + quat_rotate(q[:, 10 + f], np.array([lat, -th, 0.0]))
            pts[:, f, 4 + i] = pos[:, 10 + f] + quat_rotate(q[:, 10 + f], np.array([lat, -th, _TOE_TIP]))
    return pos, pts


def _outside_distance(p, pts):
    """Distance [m] of point p (2,) outside the convex hull of pts (N, 2) (<= 0 inside; hull may be a segment)."""
    def cross(u, w):
        return u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]

    hull = pts[np.lexsort((pts[:, 1], pts[:, 0]))]  # monotone chain
    lower, upper = [], []
    for x in hull:
        while len(lower) >= 2 and cross(lower[-1] - lower[-2], x - lower[-2]) <= 1e-12:
            lower.pop()
        lower.append(x)
    for x in reversed(hull):
        while len(upper) >= 2 and cross(upper[-1] - upper[-2], x - upper[-2]) <= 1e-12:
            upper.pop()
        upper.append(x)
    poly = np.array(lower[:-1] + upper[:-1])
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0.0, 1.0)
    d = np.linalg.norm(p - (a + u[:, None] * ab), axis=1).min()
    if poly.shape[0] >= 3 and (cross(ab, p - a) >= 0).all():
        return -d
    return d


def test_outside_distance_oracle():
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])
    assert _outside_distance(np.array([0.5, 0.4]), sq) == pytest.approx(-0.4)
    assert _outside_distance(np.array([1.3, 0.5]), sq) == pytest.approx(0.3)
    seg = np.array([[0.0, 0.0], [0.0, 1.0]])
    assert _outside_distance(np.array([0.2, 0.5]), seg) == pytest.approx(0.2)


def test_segment_com_oracle():
    # Rigidly moving the body moves the CoM with it; the standing CoM is ~0.55-0.57 H (Winter), the T-pose arms
    # raise it by ~0.02 H.
    sk = builtin_skeleton()
    rest = sk.rest_joints_smpl[None] - np.array([0.0, sk.floor_y, 0.0])
    com = segment_com(rest)[0]
    assert 0.56 * 1.70 < com[1] < 0.61 * 1.70 and abs(com[0]) < 1e-9
    np.testing.assert_allclose(segment_com(rest + [0.3, -0.2, 1.0])[0], com + [0.3, -0.2, 1.0])


def test_lipm_solver_tracks_reference():
    # A ZMP reference stepping between +-5 cm: the planned CoM's ZMP (c - k c'') follows it, the CoM sways less.
    dt, n = 0.01, 400
    t = np.arange(n) * dt
    ref = np.zeros((n, 2))
    ref[:, 1] = 0.05 * np.sign(np.sin(2 * np.pi * t / 1.0)) * (t > 0.5) * (t < 3.5)
    k = np.full(n, 0.9 / GRAVITY)
    c = plan_com_xy(dt, ref, np.ones(n), k, np.zeros(n, dtype=bool))
    p = c - k[:, None] * second_difference(c, dt)
    inner = (t > 0.6) & (t < 3.4)
    assert np.median(np.abs(p[inner, 1] - ref[inner, 1])) < 0.01
    assert 0.005 < np.abs(c[inner, 1]).max() < 0.05  # sways toward the stance side, inside the feet
    assert np.abs(np.diff(c[:4], axis=0)).max() < 1e-4  # starts at rest


def test_zmp_inside_support_and_ballistic_flight(clips):
    """Dynamic plausibility of every clip: the ZMP (cart-table model with the vertical CoM acceleration, Winter
    segment-mass CoM) lies within 2 cm of the support polygon of the sole points on the floor on >= 95 % of the
    judged contact frames, and the CoM falls with g in flight (interior flight frames, within 1 m/s²).

    Judged contact frames: both neighbours are contact frames too (the central second difference of a frame next
    to a flight mixes two phases) and the feet carry > 0.3 m·g (g + z" > 0.3 g; lighter contacts count as
    near-ballistic, as in the robot torque check, and their ZMP is ill-conditioned).
    """
    dt = 1.0 / FPS
    for name, v in clips.items():
        pos, pts = _contact_soles(v)
        com = segment_com(pos)
        acc = second_difference(com, dt)
        zmp = zmp_xy(com, dt)
        on = pts[..., 2] < 3e-3  # (T, 2, 6)
        contact = on.reshape(on.shape[0], -1).any(axis=1)
        judged = contact.copy()
        judged[1:-1] &= contact[:-2] & contact[2:]
        judged &= GRAVITY + acc[:, 2] > 0.3 * GRAVITY
        dist = np.array([_outside_distance(zmp[i], pts[i][on[i]][:, :2]) for i in np.flatnonzero(judged)])
        assert judged.sum() > 0.8 * contact.sum(), name
        assert np.mean(dist <= 0.02) >= 0.95, (name, np.mean(dist <= 0.02))
        flight = ~contact
        inner = flight.copy()
        inner[1:-1] &= flight[:-2] & flight[2:]
        inner[[0, -1]] = False
        if name.startswith(("jog", "jump")):
            assert inner.any(), name
            assert np.abs(acc[inner, 2] + GRAVITY).max() < 1.0, (name, np.abs(acc[inner, 2] + GRAVITY).max())
        else:
            assert not flight.any(), name
