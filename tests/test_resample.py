"""Resampling on one time grid: identity, up/down round trips, no spikes at 180° wraps or quaternion sign flips."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gbc_mj.load.resample import resample_linear, resample_motion, resample_quat, resample_rotvec, time_grid
from gbc_mj.transforms import quat_angle_between, quat_normalize, rotvec_to_quat
from gbc_mj.types import HumanMotion

RATES = st.sampled_from([24.0, 30.0, 50.0, 60.0, 100.0, 120.0, 120.00005, 250.0])


def _motion(rng, t, fps):
    return HumanMotion(rng.normal(size=(t, 3)), rng.normal(scale=0.5, size=(t, 21, 3)), rng.normal(size=(t, 3)),
                       1.0 / fps, fps, pose_hand_aa=rng.normal(scale=0.2, size=(t, 30, 3)))


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 300), fin=RATES, fout=RATES)
def test_grid_definition(n, fin, fout):
    i0, f = time_grid(n, fin, fout)
    m = i0.shape[0]
    assert m == math.floor((n - 1) * fout / fin + 1e-9) + 1
    s = i0 + f
    np.testing.assert_allclose(s, np.minimum(np.arange(m) * fin / fout, n - 1), atol=1e-9)
    assert (i0 >= 0).all() and (i0 <= n - 2).all() and (f >= -1e-12).all() and (f <= 1 + 1e-12).all()
    assert (m - 1) / fout <= (n - 1) / fin + 1e-9  # never extrapolates past the last source frame


@settings(max_examples=20, deadline=None)
@given(n=st.integers(2, 80), fps=RATES, seed=st.integers(0, 2**16))
def test_same_fps_is_identity(n, fps, seed):
    m = _motion(np.random.default_rng(seed), n, fps)
    assert resample_motion(m, fps) is m
    x = np.random.default_rng(seed).normal(size=(n, 4, 3))
    np.testing.assert_array_equal(resample_rotvec(x, fps, fps), x)
    np.testing.assert_array_equal(resample_linear(x, fps, fps), x)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(20, 120), fps=st.sampled_from([30.0, 50.0, 60.0]), factor=st.sampled_from([2, 3, 4]),
       seed=st.integers(0, 2**16))
def test_integer_up_then_down_is_exact(n, fps, factor, seed):
    m = _motion(np.random.default_rng(seed), n, fps)
    back = resample_motion(resample_motion(m, fps * factor), fps)
    assert back.num_frames == n
    q0 = rotvec_to_quat(m.pose_body_aa)
    q1 = rotvec_to_quat(back.pose_body_aa)
    assert quat_angle_between(q0, q1).max() < 1e-6
    np.testing.assert_allclose(back.trans_w, m.trans_w, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(fin=st.sampled_from([50.0, 60.0, 100.0]), fup=st.sampled_from([120.0, 137.0, 240.0]),
       seed=st.integers(0, 2**16))
def test_smooth_up_then_down_within_tolerance(fin, fup, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(int(2.0 * fin) + 1) / fin
    w = rng.uniform(0.5, 1.5, size=(1, 3))  # smooth rotation: angular rates ≲ 1.5 rad/s
    aa = 0.8 * np.sin(w * t[:, None] + rng.uniform(0, 6, size=(1, 3)))
    up = resample_rotvec(aa, fin, fup)
    back = resample_rotvec(up, fup, fin)
    k = back.shape[0]
    err = quat_angle_between(rotvec_to_quat(back), rotvec_to_quat(aa[:k]))
    assert k >= aa.shape[0] - 1 and err.max() < 2e-3  # rad; SLERP chord error of a smooth curve
    x = np.sin(2 * t)[:, None]
    xb = resample_linear(resample_linear(x, fin, fup), fup, fin)
    np.testing.assert_allclose(xb, x[: xb.shape[0]], atol=2e-3)


@settings(max_examples=20, deadline=None)
@given(rate=st.floats(0.5, 6.0), fout=st.sampled_from([30.0, 50.0, 90.0]), seed=st.integers(0, 2**16))
def test_no_spikes_at_180_wraps_or_sign_flips(rate, fout, seed):
    rng = np.random.default_rng(seed)
    fin = 120.0
    t = np.arange(360) / fin
    yaw = 3.0 + rate * t  # crosses π: the canonical rotation vector flips from +π·z to -π·z
    aa = np.zeros((t.shape[0], 3))
    aa[:, 2] = np.remainder(yaw + np.pi, 2 * np.pi) - np.pi
    out = resample_rotvec(aa, fin, fout)
    q = rotvec_to_quat(out)
    steps = quat_angle_between(q[1:], q[:-1])
    np.testing.assert_allclose(steps, rate / fout, atol=1e-6)  # constant angular step, no spike
    # Random sign flips of the input quaternions change nothing.
    q_in = rotvec_to_quat(aa) * rng.choice([-1.0, 1.0], size=(t.shape[0], 1))
    r = resample_quat(q_in, fin, fout)
    assert quat_angle_between(r, resample_quat(rotvec_to_quat(aa), fin, fout)).max() < 1e-7
    assert (np.sum(r[1:] * r[:-1], axis=-1) > 0).all()  # hemisphere-continuous output
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1.0, atol=1e-12)


def test_resample_motion_keeps_metadata(rng):
    m = _motion(rng, 121, 120.0)
    r = resample_motion(m, 50.0)
    assert r.num_frames == 51 and r.fps == 50.0 and r.source_fps == 120.0
    assert r.pose_hand_aa.shape == (51, 30, 3)
    # Every 12th source frame lies on the 50 Hz grid (t = 0.1 s multiples): exact there.
    np.testing.assert_allclose(r.trans_w[::5], m.trans_w[::12], atol=1e-12)
    q = quat_normalize(rotvec_to_quat(r.root_orient_aa[::5]))
    assert quat_angle_between(q, rotvec_to_quat(m.root_orient_aa[::12])).max() < 1e-7
