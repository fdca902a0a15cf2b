"""Signal filters for post-processing: Hampel outlier removal, zero-phase Butterworth low-pass, quaternion smoothing.

This is the corrected ``filt`` of the GBC converter spec (Known errors C1-C6, A9):

- Hampel: half-window semantics (window t±half_window, clipped at the ends), threshold n_sigma · 1.4826 · MAD,
  outliers replaced by the window median; vectorised with ``sliding_window_view``; a MAD floor so that flat
  segments with tiny numerical noise are not "corrected".
- Low-pass: scipy ``butter(order, cutoff, fs=1/dt, output="sos")`` + ``sosfiltfilt`` along axis 0, odd (point)
  reflection padding with an explicit length p = min(T-1, 3 × the filter's impulse-response support). The sample
  rate is always the data's own rate. No ε offset, no per-channel normalisation, no clamping.
- Quaternions: hemisphere-continuous components → Savitzky–Golay (or the Butterworth) → renormalise.

Inputs are never modified in place; every function returns new arrays.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.signal import butter, savgol_coeffs, sosfilt, sosfilt_zi, sosfiltfilt

from gbc_mj.errors import ConfigError
from gbc_mj.transforms import quat_continuity, quat_normalize

log = logging.getLogger(__name__)

MAD_SCALE = 1.4826  # MAD -> σ for Gaussian data (upstream-gbc-facts §7)


@dataclass(frozen=True)
class FilterConfig:
    """Hampel + low-pass settings (upstream defaults, upstream-gbc-facts §7 and §16).

    The sample rate is not a setting: it is always 1/dt of the data (Known error A9).
    """

    cutoff_hz: float = 5.0  # upstream filter_cutoff, the same for every robot (F4)
    order: int = 2  # upstream filter_order; zero phase doubles it to an effective 4
    hampel: bool = True
    hampel_half_window: int = 3  # upstream "window_size" = half-width: t±3, 7 samples (C5)
    hampel_n_sigma: float = 3.0  # upstream 3 × 1.4826 × MAD
    # MAD floor in the signal's units (rad for joints, m for positions): 1 mrad / 1 mm is far below any real motion
    # but far above float noise, so a flat segment's noise is not treated as outliers (C5).
    hampel_mad_floor: float = 1e-3
    pad: bool = True  # False = pad length 0 (C2: both paths work)


def hampel(x: np.ndarray, half_window: int = 3, n_sigma: float = 3.0,
           mad_floor: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Hampel outlier filter along axis 0.

    Each sample is compared with the median of the window t-half_window .. t+half_window (clipped at the ends);
    it is an outlier when |x - median| > n_sigma · 1.4826 · max(MAD, mad_floor), and is replaced by the median.

    Args:
        x: (T, ...) signal.
        half_window: window half-width [frames] (>= 1).
        n_sigma: threshold in robust standard deviations.
        mad_floor: lower bound on the MAD, in the units of ``x`` (0 reproduces upstream: any deviation from a
            flat window is an outlier).

    Returns:
        (filtered (T, ...), outlier_mask (T, ...) bool).
    """
    if half_window < 1:
        raise ConfigError(f"hampel half_window must be >= 1 frame, got {half_window}")
    x = np.asarray(x, dtype=np.float64)
    t = x.shape[0]
    out = x.copy()
    mask = np.zeros(x.shape, dtype=bool)
    if t < 3:
        return out, mask
    k = half_window
    w = 2 * k + 1
    if t >= w:
        # Interior: full windows, per signal column (C, T - 2k, w): each window contiguous in memory (the
        # partition is ~2.5x faster than on windows strided across the (T, C) layout).
        cols = np.ascontiguousarray(x.reshape(t, -1).T)
        win = sliding_window_view(cols, w, axis=1)
        if np.isfinite(x).all():  # odd window: the median is the middle order statistic (same value, ~3x faster)
            med = np.partition(win, k, axis=-1)[..., k]
            mad = np.partition(np.abs(win - med[..., None]), k, axis=-1)[..., k]
        else:  # keep np.median's NaN propagation
            med = np.median(win, axis=-1)
            mad = np.median(np.abs(win - med[..., None]), axis=-1)
        med = med.T.reshape((t - 2 * k,) + x.shape[1:])
        mad = mad.T.reshape((t - 2 * k,) + x.shape[1:])
        xi = x[k:t - k]
        thr = n_sigma * MAD_SCALE * np.maximum(mad, mad_floor)
        bad = np.abs(xi - med) > thr
        out[k:t - k] = np.where(bad, med, xi)
        mask[k:t - k] = bad
        edge = list(range(k)) + list(range(t - k, t))
    else:
        edge = list(range(t))
    for i in edge:  # at most 2k frames: windows clipped at the ends
        lo, hi = max(0, i - k), min(t, i + k + 1)
        seg = x[lo:hi]
        med = np.median(seg, axis=0)
        mad = np.median(np.abs(seg - med), axis=0)
        bad = np.abs(x[i] - med) > n_sigma * MAD_SCALE * np.maximum(mad, mad_floor)
        out[i] = np.where(bad, med, x[i])
        mask[i] = bad
    return out, mask


@functools.lru_cache(maxsize=64)
def _design(cutoff_hz: float, fs: float, order: int) -> tuple[np.ndarray, int]:
    sos = butter(order, cutoff_hz, btype="low", fs=fs, output="sos")
    # Support = samples until the impulse response stays below 1e-3 of its peak.
    n = max(64, int(20 * fs / cutoff_hz))
    h = np.abs(sosfilt(sos, np.r_[1.0, np.zeros(n - 1)]))
    above = np.nonzero(h > 1e-3 * h.max())[0]
    support = int(above[-1]) + 1 if above.size else 1
    return sos, support


def filter_support(cutoff_hz: float, dt: float, order: int = 2) -> int:
    """Impulse-response length [frames] of the Butterworth design (where |h| falls below 1e-3 of its peak)."""
    return _design(float(cutoff_hz), 1.0 / float(dt), int(order))[1]


def default_pad_len(num_frames: int, cutoff_hz: float, dt: float, order: int = 2) -> int:
    """Pad length p = min(T - 1, 3 × support) (Known error C1)."""
    return max(0, min(num_frames - 1, 3 * filter_support(cutoff_hz, dt, order)))


def lowpass(x: np.ndarray, cutoff_hz: float = 5.0, dt: float = 0.02, order: int = 2,
            pad: bool | int = True) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (sosfiltfilt, odd padding).

    Args:
        x: (T, ...) signal sampled every ``dt`` [s].
        cutoff_hz: -3 dB cutoff of the one-way design [Hz] (-6 dB after forward-backward).
        dt: sample period [s]; the sample rate is 1/dt (never a separate setting).
        order: Butterworth order of the one-way design.
        pad: True = p = min(T-1, 3 × support) frames of odd reflection at each end; False = no padding;
            an int = that many frames (capped at T-1).

    Returns:
        (T, ...) filtered copy. Sequences with T < 3 are returned unfiltered (there is no frequency content to
        remove), and so is everything when cutoff_hz >= the Nyquist rate 1/(2 dt) (a warning is logged: the
        filter would be the identity).
    """
    if not (cutoff_hz > 0 and dt > 0 and order >= 1):
        raise ConfigError(f"lowpass needs cutoff_hz > 0, dt > 0, order >= 1; got {cutoff_hz}, {dt}, {order}")
    x = np.asarray(x, dtype=np.float64)
    t = x.shape[0]
    if t < 3:
        return x.copy()
    fs = 1.0 / dt
    if cutoff_hz >= 0.5 * fs:
        log.warning("lowpass: cutoff %.3g Hz >= Nyquist %.3g Hz; returning the signal unfiltered", cutoff_hz,
                    0.5 * fs)
        return x.copy()
    sos, support = _design(float(cutoff_hz), fs, int(order))
    sos = sos.copy()  # the cached design stays pristine
    if pad is True:
        p = min(t - 1, 3 * support)
    elif pad is False:
        p = 0
    else:
        p = max(0, min(t - 1, int(pad)))
    if p == 0:
        return sosfiltfilt(sos, x, axis=0, padtype=None)
    if x.ndim == 0 or x.size == 0 or not np.isfinite(sos).all():
        return sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=p)
    return _sosfiltfilt_odd(sos, _zi(float(cutoff_hz), fs, int(order)), x, p)


@functools.lru_cache(maxsize=64)
def _zi(cutoff_hz: float, fs: float, order: int) -> np.ndarray:
    """``sosfilt_zi`` of the cached design (it depends on the design only; scipy recomputes it every call)."""
    zi = sosfilt_zi(_design(cutoff_hz, fs, order)[0])
    zi.setflags(write=False)
    return zi


def _sosfiltfilt_odd(sos: np.ndarray, zi: np.ndarray, x: np.ndarray, p: int) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=p)`` with a precomputed ``zi``.

    The same steps as scipy's (odd extension, forward pass from zi·x₀, backward pass from zi·y₀, trim), so the
    result is identical; only the per-call validation and the ``sosfilt_zi`` solve are skipped. 0 < p < T.
    """
    ext = np.concatenate((2.0 * x[:1] - x[p:0:-1], x, 2.0 * x[-1:] - x[-2:-(p + 2):-1]), axis=0)
    zi = zi.reshape((zi.shape[0], 2) + (1,) * (x.ndim - 1))
    y, _ = sosfilt(sos, ext, axis=0, zi=zi * ext[:1])
    y, _ = sosfilt(sos, y[::-1], axis=0, zi=zi * y[-1:])
    return y[::-1][p:-p]


def filt(x: np.ndarray, dt: float, cfg: FilterConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The spec's ``filt``: Hampel, then the zero-phase low-pass, at fs = 1/dt.

    Args:
        x: (T, ...) signal. dt: sample period [s]. cfg: settings (defaults: upstream constants).

    Returns:
        (filtered (T, ...), outlier_mask (T, ...) bool).
    """
    cfg = cfg or FilterConfig()
    x = np.asarray(x, dtype=np.float64)
    if cfg.hampel:
        y, mask = hampel(x, cfg.hampel_half_window, cfg.hampel_n_sigma, cfg.hampel_mad_floor)
    else:
        y, mask = x, np.zeros(x.shape, dtype=bool)
    return lowpass(y, cfg.cutoff_hz, dt, cfg.order, pad=cfg.pad), mask


@functools.lru_cache(maxsize=64)
def _savgol_rows(window: int, polyorder: int) -> np.ndarray:
    """(window, window) weights: row i evaluates the degree-``polyorder`` least-squares polynomial of a window
    at its sample i (scipy's ``savgol_coeffs(..., pos=i, use="dot")``). The middle row is the interior filter;
    the first / last half-window rows are scipy's ``mode="interp"`` edge fits."""
    return np.stack([savgol_coeffs(window, polyorder, pos=i, use="dot") for i in range(window)])


def savgol_interp(x: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    """``scipy.signal.savgol_filter(x, window, polyorder, axis=0, mode="interp")`` with the weights designed once
    per (window, polyorder) instead of on every call (~1 ms a call; the filter itself is ~0.1 ms on a clip).

    Args:
        x: (T, ...) with T >= ``window``; ``window`` odd, > ``polyorder``.
    """
    x = np.asarray(x, dtype=np.float64)
    t, h = x.shape[0], window // 2
    rows = _savgol_rows(int(window), int(polyorder))
    flat = x.reshape(t, -1)
    out = np.empty_like(flat)
    win = np.lib.stride_tricks.sliding_window_view(flat, window, axis=0)      # (T - 2h, C, window)
    out[h:t - h] = win @ rows[h]
    out[:h] = rows[:h] @ flat[:window]
    out[t - h:] = rows[window - h:] @ flat[t - window:]
    return out.reshape(x.shape)


def savgol_window_frames(window_s: float, dt: float, polyorder: int = 3) -> int:
    """Odd Savitzky–Golay window [frames] spanning ``window_s`` seconds (0.2 s at 50 fps -> 11, upstream's value)."""
    n = 2 * int(round(0.5 * window_s / dt)) + 1
    return max(n, polyorder + 2 if polyorder % 2 else polyorder + 1)


def smooth_quat(q: np.ndarray, dt: float, *, method: str = "savgol", window_s: float = 0.2, polyorder: int = 3,
                cutoff_hz: float = 5.0, order: int = 2) -> np.ndarray:
    """Smooth a rotation trajectory: hemisphere continuity → component filter → renormalise (Known error C6).

    Args:
        q: (T, 4) wxyz unit quaternions.
        dt: sample period [s].
        method: "savgol" (Savitzky–Golay, ``window_s`` seconds, ``polyorder``, interp edges; upstream HEAD),
            "butter" (the zero-phase Butterworth of :func:`lowpass`) or "none" (continuity + renormalise only).
        window_s: Savitzky–Golay window [s] (0.2 s = 11 frames at 50 fps, upstream's (11, 3)).

    Returns:
        (T, 4) unit quaternions, hemisphere-continuous. If T is shorter than the Savitzky–Golay window, the window
        shrinks to the largest odd length <= T above ``polyorder``; below that the input is only made continuous.
    """
    q = quat_continuity(quat_normalize(q))
    t = q.shape[0]
    if method == "none" or t < 3:
        return q
    if method == "savgol":
        win = savgol_window_frames(window_s, dt, polyorder)
        if win > t:
            win = t if t % 2 else t - 1
        if win <= polyorder:
            log.warning("smooth_quat: %d frames are too few for Savitzky-Golay order %d; not smoothed", t,
                        polyorder)
            return q
        y = savgol_interp(q, win, polyorder)
    elif method == "butter":
        y = lowpass(q, cutoff_hz, dt, order)
    else:
        raise ConfigError(f"smooth_quat method must be 'savgol', 'butter' or 'none', got {method!r}")
    return quat_normalize(y)
