"""The fast last-axis reductions equal NumPy's own, bit for bit (NaN included)."""

import numpy as np
import pytest

from gbc_mj import rowops


@pytest.mark.parametrize("shape", [(50, 1), (50, 3), (7, 4), (40, 7), (40, 8), (30, 29), (20, 5, 3), (3,), (0, 3)])
def test_reductions_equal_numpy(shape):
    rng = np.random.default_rng(0)
    x = rng.normal(size=shape)
    np.testing.assert_array_equal(rowops.norm(x), np.linalg.norm(x, axis=-1))
    np.testing.assert_array_equal(rowops.norm(x, keepdims=True), np.linalg.norm(x, axis=-1, keepdims=True))
    np.testing.assert_array_equal(rowops.sq_norm(x), np.add.reduce(x * x, axis=-1))
    if x.size:
        np.testing.assert_array_equal(rowops.amax(x), x.max(axis=-1))
        np.testing.assert_array_equal(rowops.amin(x), x.min(axis=-1))


def test_nan_propagates_like_numpy():
    x = np.arange(12.0).reshape(4, 3)
    x[1, 2] = np.nan
    np.testing.assert_array_equal(rowops.amax(x), x.max(axis=-1))
    np.testing.assert_array_equal(rowops.amin(x), x.min(axis=-1))
    assert np.isnan(rowops.norm(x)[1]) and np.isfinite(rowops.norm(x)[[0, 2, 3]]).all()
