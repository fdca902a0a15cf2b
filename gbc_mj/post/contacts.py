"""Kinematic foot contact: speed and height gates with hysteresis and a minimum duration (Known errors A8, B2, B4).

Contact switches ON when the foot's speed < ``speed_on_mps`` AND its height < ``height_on_m``, and OFF when the
speed > ``speed_off_mps`` OR the height > ``height_off_m``; in between it keeps its previous state (hysteresis, so
noise near a threshold does not chatter). Speed is the full 3-D speed ‖ṗ‖ of the foot point [m/s] (a foot that
rises or lands fast is not in stance), from :func:`gbc_mj.derivatives.finite_difference` along time, with T
rows. Every threshold is in m/s or m, independent of fps. Any number of feet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gbc_mj import rowops
from gbc_mj.derivatives import finite_difference
from gbc_mj.errors import ConfigError, InvalidMotion


@dataclass(frozen=True)
class ContactConfig:
    """Thresholds of the kinematic contact rule (SI units)."""

    # Spec Known error A8: 0.3-0.5 m/s (upstream's per-frame rule is ≈1.95 m/s at 50 fps; the spec's 0.05 m/s is
    # ~40× stricter than that and marks most real stance frames as swing because of retarget jitter).
    speed_on_mps: float = 0.3
    speed_off_mps: float = 0.5
    # Height of the sole above the ground [m]. A stance foot sits at ~0 ± the residual penetration/float of
    # ground alignment (a few cm for retargeted clips); 3 cm on, 5 cm off (swing clearance is typically > 5 cm).
    height_on_m: float = 0.03
    height_off_m: float = 0.05
    sole_offset_m: float = 0.0  # foot_ground_offset: sole below the measured point (B5), subtracted from heights
    min_contact_s: float = 0.06  # shorter stance blips are dropped (3 frames at 50 fps)
    min_gap_s: float = 0.04  # shorter swing gaps inside a stance are filled (2 frames at 50 fps)

    def __post_init__(self) -> None:
        if not (0 < self.speed_on_mps <= self.speed_off_mps):
            raise ConfigError(f"contact speeds need 0 < speed_on_mps <= speed_off_mps, got {self.speed_on_mps}, "
                              f"{self.speed_off_mps}")
        if not self.height_on_m <= self.height_off_m:
            raise ConfigError(f"contact heights need height_on_m <= height_off_m, got {self.height_on_m}, "
                              f"{self.height_off_m}")


def _hysteresis(on: np.ndarray, off: np.ndarray) -> np.ndarray:
    """State per frame: True where ``on``, False where ``off``, else the previous state (False before any)."""
    t = on.shape[0]
    decided = on | off
    frame = np.where(decided, np.arange(t)[:, None], -1)
    last = np.maximum.accumulate(frame, axis=0)
    col = np.arange(on.shape[1])[None, :]
    state = np.where(last >= 0, on[np.maximum(last, 0), col], False)
    return state


def _runs(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run starts, lengths and values of a 1-D bool array."""
    change = np.flatnonzero(np.diff(x.astype(np.int8))) + 1
    starts = np.r_[0, change]
    lengths = np.diff(np.r_[starts, x.size])
    return starts, lengths, x[starts]


def _min_duration(c: np.ndarray, min_on: int, min_gap: int) -> np.ndarray:
    out = c.copy()
    for f in range(c.shape[1]):
        col = out[:, f]
        if min_gap > 1:
            st, ln, val = _runs(col)
            for s0, n, v in zip(st, ln, val, strict=True):
                if not v and n < min_gap and s0 > 0 and s0 + n < col.size:  # interior gaps only
                    col[s0:s0 + n] = True
        if min_on > 1:
            st, ln, val = _runs(col)
            for s0, n, v in zip(st, ln, val, strict=True):
                if v and n < min_on:
                    col[s0:s0 + n] = False
        out[:, f] = col
    return out


def kinematic_contacts(foot_pos_w: np.ndarray, foot_height_m: np.ndarray, dt: float,
                       cfg: ContactConfig | None = None) -> np.ndarray:
    """Per-frame, per-foot stance flags from foot kinematics.

    Args:
        foot_pos_w: (T, F, 3) foot point positions, world, on the final ground-aligned trajectory [m].
        foot_height_m: (T, F) sole height above the ground [m] (e.g. the replay's foot-floor distance).
        dt: frame period [s].
        cfg: thresholds (default :class:`ContactConfig`).

    Returns:
        (T, F) bool contact flags.
    """
    cfg = cfg or ContactConfig()
    p = np.asarray(foot_pos_w, dtype=np.float64)
    h = np.asarray(foot_height_m, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 3 or h.shape != p.shape[:2]:
        raise InvalidMotion(f"kinematic_contacts: foot_pos_w must be (T, F, 3) and foot_height_m (T, F); got "
                            f"{p.shape} and {h.shape}")
    if not (np.isfinite(p).all() and np.isfinite(h).all()):
        raise InvalidMotion("kinematic_contacts: non-finite foot positions or heights")
    speed = rowops.norm(finite_difference(p, dt))
    hh = h - cfg.sole_offset_m
    on = (speed < cfg.speed_on_mps) & (hh < cfg.height_on_m)
    off = (speed > cfg.speed_off_mps) | (hh > cfg.height_off_m)
    c = _hysteresis(on, off & ~on)
    min_on = max(1, math.ceil(cfg.min_contact_s / dt - 1e-9))
    min_gap = max(1, math.ceil(cfg.min_gap_s / dt - 1e-9))
    return _min_duration(c, min_on, min_gap)
