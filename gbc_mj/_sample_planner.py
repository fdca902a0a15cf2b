"""Dynamics helpers of the procedural sample generator (:mod:`gbc_mj.samples`).

* :func:`segment_com` — whole-body centre of mass from the 22 SMPL joint positions with Winter's segment mass
  fractions and centre-of-mass locations (Winter, "Biomechanics and Motor Control of Human Movement", 4th ed. 2009,
  Table 4.1, after Dempster 1955).
* :func:`plan_com_xy` — horizontal CoM trajectory whose zero-moment point tracks a ZMP reference (a least-squares
  preview solve of the cart-table / linear-inverted-pendulum model over the whole clip, Kajita et al. 2003), with
  ballistic (zero horizontal acceleration) flight phases.
* :func:`zmp_xy` — the ZMP of a CoM trajectory, ``p = c_xy − c_z / (g + c̈_z) · c̈_xy`` (floor at z = 0; the
  rate of change of the angular momentum about the CoM is neglected, as in the cart-table model).
* :func:`hermite` — piecewise cubic Hermite interpolation (vertical CoM profiles with prescribed velocities).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solveh_banded

GRAVITY = 9.81  # [m/s²]

# Winter Table 4.1 (fraction of body mass, CoM location as a fraction of the segment from the proximal joint).
# Segments are (proximal joint, distal joint, mass fraction, CoM fraction), SMPL joint indices.
_SEGMENTS: tuple[tuple[int, int, float, float], ...] = (
    (1, 4, 0.100, 0.433), (2, 5, 0.100, 0.433),      # thighs: hip -> knee
    (4, 7, 0.0465, 0.433), (5, 8, 0.0465, 0.433),    # legs (shanks): knee -> ankle
    (7, 10, 0.0145, 0.50), (8, 11, 0.0145, 0.50),    # feet: ankle -> toe base
    (16, 18, 0.028, 0.436), (17, 19, 0.028, 0.436),  # upper arms: shoulder -> elbow
    (18, 20, 0.016, 0.430), (19, 21, 0.016, 0.430),  # forearms: elbow -> wrist
    (20, 20, 0.006, 0.0), (21, 21, 0.006, 0.0),      # hands, lumped at the wrist joint
    (0, 0, 0.142, 0.0),                              # pelvis, at the SMPL pelvis joint
    (3, 6, 0.139, 0.50),                             # abdomen: spine1 -> spine2
    (9, 12, 0.216, 0.30),                            # thorax: spine3 -> neck
    (15, 15, 0.081, 0.0),                            # head and neck, at the head joint
)
_MASS = np.array([s[2] for s in _SEGMENTS])


def segment_com(pos: np.ndarray) -> np.ndarray:
    """Whole-body centre of mass from joint positions.

    Args:
        pos: (T, 22, 3) SMPL joint positions [m].

    Returns:
        (T, 3) centre of mass [m] (segment-mass-weighted mean of the segment centres; masses sum to 1).
    """
    prox = np.array([s[0] for s in _SEGMENTS])
    dist = np.array([s[1] for s in _SEGMENTS])
    frac = np.array([s[3] for s in _SEGMENTS])[None, :, None]
    centres = pos[:, prox] + frac * (pos[:, dist] - pos[:, prox])
    return np.einsum("s,tsi->ti", _MASS / _MASS.sum(), centres)


def second_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """Central second derivative along axis 0 (one-sided copies at the ends) [units/s²]."""
    a = np.zeros_like(x)
    a[1:-1] = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / dt**2
    if x.shape[0] > 2:
        a[0], a[-1] = a[1], a[-2]
    return a


def zmp_xy(com: np.ndarray, dt: float) -> np.ndarray:
    """ZMP of a CoM trajectory (T, 3) [m] -> (T, 2) [m], floor at z = 0 (cart-table model with vertical motion)."""
    acc = second_difference(com, dt)
    k = com[:, 2] / np.maximum(GRAVITY + acc[:, 2], 0.5)
    return com[:, :2] - k[:, None] * acc[:, :2]


def hermite(knots: np.ndarray, values: np.ndarray, slopes: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Piecewise cubic Hermite curve through (knots, values) with the given slopes, evaluated at ``t``."""
    knots = np.asarray(knots, dtype=np.float64)
    i = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    h = knots[i + 1] - knots[i]
    s = np.clip((t - knots[i]) / h, 0.0, 1.0)
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * values[i] + h10 * h * slopes[i] + h01 * values[i + 1] + h11 * h * slopes[i + 1]


def _accumulate(m: np.ndarray, start: np.ndarray, coef: np.ndarray) -> None:
    """Add Σ_rows coefᵀ·coef of stencil rows (row r touches columns start[r] + 0..w-1) to the normal matrix m."""
    w = coef.shape[1]
    for i in range(w):
        for j in range(w):
            np.add.at(m, (start + i, start + j), coef[:, i] * coef[:, j])


def plan_com_xy(dt: float, zmp_ref: np.ndarray, weight: np.ndarray, k: np.ndarray, flight: np.ndarray, *,
                jerk_weight: float = 2e-4) -> np.ndarray:
    """Horizontal CoM trajectory whose ZMP ``c − k·c̈`` tracks ``zmp_ref`` (weighted least squares).

    Minimises Σ weight²·|c − k·c̈ − p_ref|² + jerk_weight²·Σ|c⃛|² + 10⁴·Σ_flight |k·c̈|² with the clip starting
    and ending at rest (zero velocity over three frames, stiff). The cost is banded, so this is one small banded solve
    per axis (O(T)).

    Args:
        dt: frame interval [s].
        zmp_ref: (T, 2) ZMP reference [m].
        weight: (T,) tracking weight (0 in flight; lower in double support, where any point between the feet is
            fine).
        k: (T,) pendulum constant z_c / (g + z̈_c) [s²].
        flight: (T,) bool, frames without ground contact (horizontal CoM acceleration must vanish).
        jerk_weight: smoothness weight [m per m/s³].

    Returns:
        (T, 2) CoM positions [m].
    """
    n = zmp_ref.shape[0]
    m = np.zeros((n, n))
    rhs = np.zeros((n, 2))
    # ZMP rows (interior frames): w·(k/dt²·(−c[t−1] + 2c[t] − c[t+1]) + c[t]) ... = w·p_ref.
    idx = np.arange(1, n - 1)
    kk = k[idx] / dt**2
    fl = flight[idx]
    rw = np.where(fl, 100.0, weight[idx])  # row weights; a flight row asks k·c̈ = 0
    coef = np.stack((-kk, np.where(fl, 0.0, 1.0) + 2 * kk, -kk), axis=1) * rw[:, None]
    _accumulate(m, idx - 1, coef)
    target = np.where(fl, 0.0, rw)[:, None] * zmp_ref[idx]
    for j in range(3):
        np.add.at(rhs, idx - 1 + j, coef[:, j:j + 1] * target)
    # Jerk rows.
    js = np.arange(0, n - 3)
    jc = np.tile(np.array([-1.0, 3.0, -3.0, 1.0]) * jerk_weight / dt**3, (js.shape[0], 1))
    _accumulate(m, js, jc)
    # At rest at both ends: zero velocity over the first and last three frames (stiff); the position itself is
    # left to the ZMP rows (at rest the ZMP is the CoM), so gait initiation can shift the CoM first.
    stiff = 1e3
    for i in (0, 1, n - 3, n - 2):
        _accumulate(m, np.array([i]), np.array([[-stiff, stiff]]))
    u = 3
    ab = np.zeros((u + 1, n))
    for d in range(u + 1):
        ab[u - d, d:] = np.diagonal(m, d)
    return solveh_banded(ab, rhs)
