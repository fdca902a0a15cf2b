"""Every time derivative in gbc_mj comes from here (central differences, one-sided at the ends), taking dt [s]."""

from __future__ import annotations

import numpy as np


def finite_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """d x / d t along axis 0 [units/s]; (T, ...) -> (T, ...).

    Second-order central differences inside, first-order one-sided at the two ends (numpy.gradient), so a
    linear ramp gives its exact slope on every frame.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 2:
        return np.zeros_like(x)
    return np.gradient(x, dt, axis=0)
