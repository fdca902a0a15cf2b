"""Hampel, Butterworth low-pass and quaternion smoothing (spec Known errors C1-C6)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, filtfilt, savgol_filter, sosfiltfilt

from gbc_mj.errors import ConfigError
from gbc_mj.post.filters import (
    FilterConfig,
    default_pad_len,
    filt,
    filter_support,
    hampel,
    lowpass,
    savgol_interp,
    smooth_quat,
)
from gbc_mj.transforms import quat_angle_between, quat_from_yaw, quat_normalize


def _hampel_slow(x: np.ndarray, k: int, n_sigma: float, floor: float) -> tuple[np.ndarray, np.ndarray]:
    out = x.copy()
    mask = np.zeros(x.shape, bool)
    for i in range(x.shape[0]):
        seg = x[max(0, i - k): i + k + 1]
        med = np.median(seg, axis=0)
        mad = np.median(np.abs(seg - med), axis=0)
        bad = np.abs(x[i] - med) > n_sigma * 1.4826 * np.maximum(mad, floor)
        out[i] = np.where(bad, med, x[i])
        mask[i] = bad
    return out, mask


@pytest.mark.parametrize("t", [3, 5, 7, 8, 50])
@pytest.mark.parametrize("k", [1, 3])
def test_hampel_matches_slow_loop(rng: np.random.Generator, t: int, k: int) -> None:
    x = rng.normal(size=(t, 4))
    x[t // 2, 1] += 25.0
    got, mask = hampel(x, k, 3.0, 1e-3)
    ref, ref_mask = _hampel_slow(x, k, 3.0, 1e-3)
    np.testing.assert_array_equal(mask, ref_mask)
    np.testing.assert_allclose(got, ref)


def test_hampel_removes_spike_and_keeps_steps_and_input() -> None:
    x = np.zeros((40, 2))
    x[20:, 0] = 1.0  # a real step
    x[10, 1] = 5.0  # a one-frame glitch
    x0 = x.copy()
    y, mask = hampel(x)
    np.testing.assert_array_equal(x, x0)  # input untouched
    assert mask[10, 1] and mask.sum() == 1
    assert y[10, 1] == 0.0
    np.testing.assert_array_equal(y[:, 0], x[:, 0])


def test_hampel_mad_floor_spares_tiny_noise() -> None:
    x = np.zeros((30, 1))
    x[15] = 1e-6  # float noise on a flat segment
    assert not hampel(x, mad_floor=1e-3)[1].any()
    assert hampel(x, mad_floor=0.0)[1].sum() == 1  # upstream behaviour: any deviation is an outlier


def test_lowpass_matches_filtfilt_with_same_padding(rng: np.random.Generator) -> None:
    dt = 0.02
    x = np.cumsum(rng.normal(size=(300, 3)), axis=0)
    p = default_pad_len(300, 5.0, dt)
    b, a = butter(2, 5.0, fs=50.0)
    ref = filtfilt(b, a, x, axis=0, padtype="odd", padlen=p)
    np.testing.assert_allclose(lowpass(x, 5.0, dt), ref, atol=1e-9)
    sos = butter(2, 5.0, fs=50.0, output="sos")
    np.testing.assert_allclose(lowpass(x, 5.0, dt), sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=p), atol=1e-12)


def test_lowpass_preserves_lines_and_constants_no_bias() -> None:
    t = np.arange(200) * 0.02
    x = np.stack((0.7 * t - 0.3, np.zeros_like(t), np.full_like(t, 2.5)), axis=1)
    y = lowpass(x, 5.0, 0.02)
    np.testing.assert_allclose(y, x, atol=1e-9)  # odd padding keeps a ramp exact; no ε, no clamp at ±1


def test_lowpass_response_and_sample_rate_is_data_rate() -> None:
    for fps in (30.0, 50.0, 120.0):
        dt = 1.0 / fps
        t = np.arange(int(20 * fps)) * dt
        for f, gain in ((1.0, 1.0), (5.0, 0.5), (12.0, 0.0)):
            if f >= fps / 2:
                continue
            y = lowpass(np.sin(2 * np.pi * f * t), 5.0, dt)
            mid = slice(len(t) // 4, 3 * len(t) // 4)
            amp = np.sqrt(2 * np.mean(y[mid] ** 2))
            assert amp == pytest.approx(gain, abs=0.04), (fps, f, amp)


def test_lowpass_short_and_no_padding_paths() -> None:
    for t in (1, 2):
        x = np.arange(t, dtype=float)[:, None]
        np.testing.assert_array_equal(lowpass(x, 5.0, 0.02), x)
    for t in (3, 4, 10, 25):
        x = np.linspace(0, 1, t)[:, None] + np.sin(np.arange(t))[:, None]
        y = lowpass(x, 5.0, 0.02)
        assert y.shape == x.shape and np.isfinite(y).all()
    x = np.sin(np.arange(100) * 0.3)[:, None]
    y0 = lowpass(x, 5.0, 0.02, pad=False)
    assert y0.shape == x.shape and np.isfinite(y0).all()
    assert filter_support(5.0, 0.02) > 5


def test_lowpass_above_nyquist_is_identity_and_bad_config_raises() -> None:
    x = np.sin(np.arange(30.0))[:, None]
    np.testing.assert_array_equal(lowpass(x, 5.0, 1 / 8.0), x)
    with pytest.raises(ConfigError, match="cutoff_hz"):
        lowpass(x, -1.0, 0.02)
    with pytest.raises(ConfigError, match="half_window"):
        hampel(x, 0)


def test_filt_hampel_then_lowpass(rng: np.random.Generator) -> None:
    t = np.arange(200) * 0.02
    x = np.sin(2 * np.pi * 0.5 * t)[:, None] + 0.0 * t[:, None]
    x[100] += 3.0
    x0 = x.copy()
    y, mask = filt(x, 0.02, FilterConfig())
    np.testing.assert_array_equal(x, x0)
    assert mask[100, 0]
    assert np.abs(y - np.sin(2 * np.pi * 0.5 * t)[:, None]).max() < 0.02


def test_smooth_quat_unit_continuous_and_sign_invariant(rng: np.random.Generator) -> None:
    t = np.arange(120) * 0.02
    q = quat_from_yaw(1.5 * t)
    noisy = quat_normalize(q + rng.normal(scale=0.01, size=q.shape))
    flipped = noisy * np.where(rng.random((120, 1)) < 0.3, -1.0, 1.0)
    for method in ("savgol", "butter"):
        a = smooth_quat(noisy, 0.02, method=method)
        b = smooth_quat(flipped, 0.02, method=method)
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-12)
        assert (np.sum(a[1:] * a[:-1], axis=1) > 0).all()
        assert quat_angle_between(a, b).max() < 1e-6  # arccos resolution
        rms = np.sqrt(np.mean(quat_angle_between(a, q) ** 2))
        assert rms < 0.6 * np.sqrt(np.mean(quat_angle_between(noisy, q) ** 2))
    # A clean constant-rate spin is a polynomial-free rotation but Savitzky-Golay keeps it to ~1e-4 rad.
    assert quat_angle_between(smooth_quat(q, 0.02), q).max() < 1e-3
    short = smooth_quat(q[:4], 0.02)
    assert short.shape == (4, 4)
    with pytest.raises(ConfigError, match="method"):
        smooth_quat(q, 0.02, method="mean")


def test_debug_plots_write_png(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("matplotlib")
    from gbc_mj.post.plots import plot_filter_response, plot_trajectory  # noqa: PLC0415 - matplotlib: optional

    q = quat_from_yaw(np.linspace(0, 1, 40))
    a = plot_trajectory(np.random.default_rng(0).random((40, 3)), q, tmp_path / "t.png", title="x")
    b = plot_filter_response(np.zeros((40, 2)), np.ones((40, 2)), 0.02, tmp_path / "f.png", cyclic_subseq=(5, 30))
    assert a.stat().st_size > 1000 and b.stat().st_size > 1000


@pytest.mark.parametrize("t, window, polyorder", [(601, 11, 3), (11, 11, 3), (12, 11, 3), (40, 7, 2), (9, 5, 4)])
def test_savgol_interp_equals_scipy(rng: np.random.Generator, t: int, window: int, polyorder: int) -> None:
    x = rng.normal(size=(t, 4)).cumsum(axis=0)
    want = savgol_filter(x, window, polyorder, axis=0, mode="interp")
    np.testing.assert_allclose(savgol_interp(x, window, polyorder), want, rtol=0, atol=1e-12 * np.abs(want).max())
