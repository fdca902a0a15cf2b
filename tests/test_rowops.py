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


def test_frame_stack_helpers_equal_numpy() -> None:
    """The batched 3x3 helpers the leg FK uses equal NumPy's matmul / cross; runs of a mask as half-open ranges."""
    rng = np.random.default_rng(3)
    r, m, v = rng.normal(size=(7, 3, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
    np.testing.assert_allclose(rowops.matmul_const(r, m), r @ m, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(rowops.matvec_const(r, v), r @ v, rtol=1e-14, atol=1e-14)
    a, b = rng.normal(size=(5, 3, 4)), rng.normal(size=(5, 3, 4))
    np.testing.assert_allclose(rowops.cross_axis1(a, b), np.cross(a, b, axis=1), rtol=1e-14, atol=1e-14)
    assert rowops.true_runs(np.array([1, 1, 0, 1, 0, 0, 1], bool)) == [(0, 2), (3, 4), (6, 7)]
    assert rowops.true_runs(np.zeros(4, bool)) == []
