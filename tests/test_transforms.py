"""Property tests of gbc_mj.transforms (hypothesis): quaternion <-> matrix <-> rotation vector round trips, the
Hamilton product (associative, conjugate = inverse, a homomorphism onto matrix products), quat_rotate against
the matrix, and the yaw / slerp / angle helpers.

Oracles independent of the module: Rodrigues' formula for the rotation vector's matrix, scipy's Rotation for
the quaternion's matrix, and the group laws themselves. Batches of 1..8 rows exercise the vectorised paths.
Quaternions are drawn from the 4-cube, kept when their norm is > 0.1 (no near-zero input to normalise) and
normalised; rotation vectors have |θ| < π - 1e-3 where the canonical representative is unique (at θ = π, r
and -r are the same rotation), down to θ = 0 and tiny angles (the series branches).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gbc_mj.transforms import (
    mat_to_quat,
    mat_to_rotvec,
    quat_angle_between,
    quat_conj,
    quat_from_yaw,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_rotate_inverse,
    quat_slerp,
    quat_to_mat,
    quat_to_rotvec,
    rotvec_to_mat,
    rotvec_to_quat,
    yaw_of_quat,
)

PROPS = settings(max_examples=80, deadline=None)  # cheap examples: ~0.25 s a test (checked at 2,000 each)
TOL = 1e-12  # plain float64 arithmetic on unit-size numbers
PI_MARGIN = 1e-3  # [rad] rotation vectors stay this far below π

_unit = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


def _normalised(c: tuple[float, ...]) -> np.ndarray:
    v = np.array(c, dtype=np.float64)
    return v / np.linalg.norm(v)


unit_quats = st.tuples(_unit, _unit, _unit, _unit).filter(lambda c: np.linalg.norm(c) > 0.1).map(_normalised)
directions = st.tuples(_unit, _unit, _unit).filter(lambda c: np.linalg.norm(c) > 0.1).map(_normalised)
vectors = st.tuples(*[st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)] * 3).map(np.array)
angles = st.floats(0.0, np.pi - PI_MARGIN, allow_nan=False)
rotvecs = st.tuples(directions, angles).map(lambda da: da[0] * da[1])


def batches(elements: st.SearchStrategy[np.ndarray]) -> st.SearchStrategy[np.ndarray]:
    return st.lists(elements, min_size=1, max_size=8).map(np.stack)


def _same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> None:
    """Unit quaternions a and b are one rotation (q and -q are), compared through their matrices."""
    np.testing.assert_allclose(quat_to_mat(a), quat_to_mat(b), atol=atol)


def _rodrigues(r: np.ndarray) -> np.ndarray:
    """R = I + sinθ K + (1 - cosθ) K² for one rotation vector r = θ k (the oracle, written out)."""
    theta = float(np.linalg.norm(r))
    if theta == 0.0:
        return np.eye(3)
    kx, ky, kz = r / theta
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


# ------------------------------------------------------------------------------------- quaternion <-> matrix
@PROPS
@given(q=batches(unit_quats))
def test_quat_to_mat_is_a_rotation_equal_to_scipys(q: np.ndarray) -> None:
    m = quat_to_mat(q)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=TOL)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=TOL)
    np.testing.assert_allclose(m, Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=TOL)
    np.testing.assert_allclose(quat_to_mat(-q), m, atol=TOL)  # q and -q: one rotation


@PROPS
@given(q=batches(unit_quats), scale=st.floats(0.2, 5.0))
def test_quat_to_mat_normalises_its_input(q: np.ndarray, scale: float) -> None:
    np.testing.assert_allclose(quat_to_mat(scale * q), quat_to_mat(q, normalize=False), atol=1e-11)


@PROPS
@given(q=batches(unit_quats))
def test_mat_to_quat_round_trip_canonical_w(q: np.ndarray) -> None:
    back = mat_to_quat(quat_to_mat(q))
    assert (back[:, 0] >= 0).all()  # the w >= 0 representative
    np.testing.assert_allclose(np.linalg.norm(back, axis=-1), 1.0, atol=TOL)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=-1)), 1.0, atol=1e-9)  # ±q
    clear = np.abs(q[:, 0]) > 1e-6  # w clear of 0: the sign is determined, back is q with w made >= 0
    np.testing.assert_allclose(back[clear], (q * np.sign(q[:, :1]))[clear], atol=1e-9)


# ------------------------------------------------------------------------------------------ Hamilton product
@PROPS
@given(a=batches(unit_quats), b=unit_quats, c=unit_quats)
def test_quat_mul_is_associative_and_keeps_unit_norm(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    np.testing.assert_allclose(quat_mul(quat_mul(a, b), c), quat_mul(a, quat_mul(b, c)), atol=TOL)
    np.testing.assert_allclose(np.linalg.norm(quat_mul(a, b), axis=-1), 1.0, atol=TOL)


@PROPS
@given(q=batches(unit_quats))
def test_conjugate_is_the_inverse(q: np.ndarray) -> None:
    ident = np.broadcast_to([1.0, 0.0, 0.0, 0.0], q.shape)
    np.testing.assert_allclose(quat_mul(q, quat_conj(q)), ident, atol=TOL)
    np.testing.assert_allclose(quat_mul(quat_conj(q), q), ident, atol=TOL)
    np.testing.assert_allclose(quat_to_mat(quat_conj(q)), np.swapaxes(quat_to_mat(q), -1, -2), atol=TOL)
    np.testing.assert_array_equal(quat_conj(quat_conj(q)), q)


@PROPS
@given(a=batches(unit_quats), b=unit_quats)
def test_product_of_quaternions_is_the_product_of_matrices(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(quat_to_mat(quat_mul(a, b)), quat_to_mat(a) @ quat_to_mat(b), atol=TOL)
    np.testing.assert_allclose(quat_conj(quat_mul(a, b)), quat_mul(quat_conj(b), quat_conj(a)), atol=TOL)


# ------------------------------------------------------------------------------------------------ quat_rotate
@PROPS
@given(q=batches(unit_quats), v=vectors)
def test_quat_rotate_equals_the_matrix_and_inverts(q: np.ndarray, v: np.ndarray) -> None:
    rotated = quat_rotate(q, v)
    np.testing.assert_allclose(rotated, np.einsum("nij,j->ni", quat_to_mat(q), v), atol=1e-11)
    np.testing.assert_allclose(np.linalg.norm(rotated, axis=-1), np.linalg.norm(v), atol=1e-11)
    np.testing.assert_allclose(quat_rotate_inverse(q, rotated), np.broadcast_to(v, rotated.shape), atol=1e-11)


@PROPS
@given(a=batches(unit_quats), b=unit_quats, v=vectors)
def test_rotating_by_a_product_is_rotating_twice(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> None:
    np.testing.assert_allclose(quat_rotate(quat_mul(a, b), v), quat_rotate(a, quat_rotate(b, v)), atol=1e-11)


# -------------------------------------------------------------------------------------------- rotation vectors
@PROPS
@given(r=batches(rotvecs))
def test_rotvec_round_trips(r: np.ndarray) -> None:
    q = rotvec_to_quat(r)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=TOL)
    np.testing.assert_allclose(quat_to_rotvec(q), r, atol=1e-10)
    np.testing.assert_allclose(mat_to_rotvec(rotvec_to_mat(r)), r, atol=1e-9)


@PROPS
@given(r=batches(rotvecs))
def test_rotvec_to_mat_is_rodrigues(r: np.ndarray) -> None:
    np.testing.assert_allclose(rotvec_to_mat(r), np.stack([_rodrigues(x) for x in r]), atol=TOL)
    np.testing.assert_allclose(quat_to_mat(rotvec_to_quat(-r)), np.swapaxes(rotvec_to_mat(r), -1, -2), atol=TOL)


@PROPS
@given(q=batches(unit_quats))
def test_quat_to_rotvec_is_canonical_for_every_rotation(q: np.ndarray) -> None:
    """Including angles at π (w = 0): |θ| <= π, and the rotation vector gives back the same rotation."""
    r = quat_to_rotvec(q)
    assert (np.linalg.norm(r, axis=-1) <= np.pi + 1e-12).all()
    _same_rotation(rotvec_to_quat(r), q)
    signed = q[:, 0] != 0  # at w = 0 exactly θ = π, and r, -r are the same rotation (hypothesis draws w = 0)
    np.testing.assert_allclose(r[signed], quat_to_rotvec(-q)[signed], atol=1e-9)  # ±q: one rotation vector


@PROPS
@given(a=batches(unit_quats), r=rotvecs)
def test_angle_between_is_the_relative_rotation_angle(a: np.ndarray, r: np.ndarray) -> None:
    b = quat_mul(a, rotvec_to_quat(r))
    np.testing.assert_allclose(quat_angle_between(a, b), np.linalg.norm(r), atol=1e-6)  # arccos near 1: ~1e-8
    np.testing.assert_allclose(quat_angle_between(a, -b), quat_angle_between(a, b), atol=TOL)
    np.testing.assert_allclose(quat_angle_between(a, a), 0.0, atol=1e-6)


# ---------------------------------------------------------------------------------------------- yaw and slerp
@PROPS
@given(yaw=st.floats(-np.pi + 1e-9, np.pi - 1e-9), tilt=st.floats(-1.2, 1.2))
def test_yaw_round_trip_and_survives_pitch(yaw: float, tilt: float) -> None:
    q = quat_from_yaw(np.array([yaw]))
    np.testing.assert_allclose(yaw_of_quat(q), [yaw], atol=1e-12)
    pitched = quat_mul(q, rotvec_to_quat(np.array([0.0, tilt, 0.0])))  # pitch about the body y axis (|tilt| < π/2)
    np.testing.assert_allclose(yaw_of_quat(pitched), [yaw], atol=1e-9)


@PROPS
@given(a=batches(unit_quats), r=rotvecs, t=st.floats(0.0, 1.0))
def test_slerp_runs_along_the_shortest_arc_at_constant_speed(a: np.ndarray, r: np.ndarray, t: float) -> None:
    b = quat_mul(a, rotvec_to_quat(r))
    flipped = -b  # the same rotation in the other hemisphere: slerp takes the short way all the same
    s = quat_slerp(a, flipped, np.full(a.shape[0], t))
    np.testing.assert_allclose(np.linalg.norm(s, axis=-1), 1.0, atol=TOL)
    theta = float(np.linalg.norm(r))
    np.testing.assert_allclose(quat_angle_between(a, s), t * theta, atol=1e-6)
    np.testing.assert_allclose(quat_angle_between(s, b), (1.0 - t) * theta, atol=1e-6)
    _same_rotation(quat_slerp(a, b, np.zeros(a.shape[0])), a)
    _same_rotation(quat_slerp(a, b, np.ones(a.shape[0])), b)


@PROPS
@given(q=batches(unit_quats), scale=st.floats(0.2, 5.0))
def test_normalize_is_idempotent(q: np.ndarray, scale: float) -> None:
    n = quat_normalize(scale * q)
    np.testing.assert_allclose(n, q, atol=TOL)
    np.testing.assert_allclose(quat_normalize(n), n, atol=TOL)
