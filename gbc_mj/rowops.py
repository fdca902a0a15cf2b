"""Reductions over a short last axis (xyz, wxyz, a handful of feet or joints), done fast.

NumPy 2.x reduces a short innermost axis row by row: ``np.linalg.norm(v, axis=-1)`` on (2500, 3) positions costs
~46 µs and ``a.max(axis=-1)`` ~100 µs (40-60 ns per row), while the same work laid out across rows, one
vectorised operation per component, is 5-10x faster (measured on the 2-core VM, numpy 2.4). The pipeline does
this on every clip for every frame, so these helpers are used on its hot paths. Results equal NumPy's exactly:
the components are combined in the same order (sequentially, as NumPy does for axes shorter than 8; longer
axes are left to NumPy).
"""

from __future__ import annotations

import numpy as np

_SHORT = 7  # up to this many components (NumPy sums 8 and more pairwise): one operation per component


def sq_norm(x: np.ndarray) -> np.ndarray:
    """Squared Euclidean norm over the last axis, (...)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[-1]
    if n > _SHORT or n == 0:
        return np.add.reduce(x * x, axis=-1)
    s = x[..., 0] * x[..., 0]
    for k in range(1, n):
        s += x[..., k] * x[..., k]
    return s


def norm(x: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """Euclidean norm over the last axis (== ``np.linalg.norm(x, axis=-1)``), (...) or (..., 1)."""
    r = np.sqrt(sq_norm(x))
    return r[..., None] if keepdims else r


def _columns(x: np.ndarray) -> np.ndarray:
    """The last axis first, contiguous (``.T`` for 2-D arrays: ``np.moveaxis`` costs ~5 µs of axis handling)."""
    return np.ascontiguousarray(x.T if x.ndim == 2 else np.moveaxis(x, -1, 0))


def amax(x: np.ndarray) -> np.ndarray:
    """Maximum over the last axis (NaN-propagating, == ``x.max(axis=-1)``)."""
    x = np.asarray(x)
    return np.max(_columns(x), axis=0) if x.ndim > 1 and x.shape[-1] else x.max(axis=-1)


def amin(x: np.ndarray) -> np.ndarray:
    """Minimum over the last axis (NaN-propagating, == ``x.min(axis=-1)``)."""
    x = np.asarray(x)
    return np.min(_columns(x), axis=0) if x.ndim > 1 and x.shape[-1] else x.min(axis=-1)


# -- stacks of 3x3 frames against constants, and boolean runs ----------------------------------------------------
def matmul_const(r: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(T, 3, 3) @ constant (3, 3) as one (3T, 3) x (3, 3) product (numpy's batched matmul is slower here)."""
    return (r.reshape(-1, 3) @ m).reshape(r.shape)


def matvec_const(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(T, 3, 3) @ constant (3,) -> (T, 3)."""
    return (r.reshape(-1, 3) @ v).reshape(r.shape[:-1])


def cross_axis1(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product along axis 1 of (T, 3, J) arrays (np.cross's axis shuffling costs more than the maths)."""
    return np.stack((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), axis=1)


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in a (T,) mask as half-open ``(start, end)`` frame ranges, in order."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))
