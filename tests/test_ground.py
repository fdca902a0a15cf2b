"""Initial-pose normalisation (C7) and robust ground offset (B6)."""

from __future__ import annotations

import numpy as np
import pytest
from _post_fixtures import walking_motion

from gbc_mj.errors import InvalidMotion
from gbc_mj.post.ground import normalize_initial_pose, robust_ground_offset
from gbc_mj.transforms import quat_from_yaw, quat_mul, quat_rotate, quat_to_mat, rotvec_to_quat, yaw_of_quat


def test_frame0_at_origin_zero_heading_height_kept() -> None:
    m = walking_motion()
    out = normalize_initial_pose(m)
    np.testing.assert_allclose(out.root_pos_w[0, :2], 0.0, atol=1e-12)
    assert out.root_pos_w[0, 2] == pytest.approx(m.root_pos_w[0, 2])
    assert yaw_of_quat(out.root_quat_w[0]) == pytest.approx(0.0, abs=1e-12)  # exact although frame 0 is tilted
    r0 = quat_to_mat(out.root_quat_w[0])
    assert abs(r0[1, 0]) < 1e-12 and r0[0, 0] > 0


def test_same_rigid_transform_on_every_frame() -> None:
    m = walking_motion()
    out = normalize_initial_pose(m)
    # Relative poses (frame 0 -> frame t) are invariant under one rigid world transform.
    rel_in = quat_rotate(quat_mul(np.array([1.0, 0, 0, 0]), m.root_quat_w[0] * [1, -1, -1, -1]),
                         m.root_pos_w - m.root_pos_w[0])
    rel_out = quat_rotate(out.root_quat_w[0] * [1, -1, -1, -1], out.root_pos_w - out.root_pos_w[0])
    np.testing.assert_allclose(rel_in, rel_out, atol=1e-12)
    np.testing.assert_allclose(out.root_pos_w[:, 2], m.root_pos_w[:, 2], atol=1e-12)
    dyaw = np.angle(np.exp(1j * (yaw_of_quat(out.root_quat_w) - yaw_of_quat(m.root_quat_w))))
    np.testing.assert_allclose(dyaw, dyaw[0], atol=1e-9)
    # The human root orientation got the same heading change; the body pose did not change.
    np.testing.assert_allclose(out.human_pose_aa[:, 3:], m.human_pose_aa[:, 3:])
    hq_in, hq_out = rotvec_to_quat(m.human_pose_aa[:, :3]), rotvec_to_quat(out.human_pose_aa[:, :3])
    expect = quat_mul(quat_from_yaw(dyaw[0]), hq_in)
    np.testing.assert_allclose(np.abs(np.sum(expect * hq_out, axis=1)), 1.0, atol=1e-9)
    np.testing.assert_array_equal(m.joint_pos, out.joint_pos)


def test_ground_offset_robust_to_one_glitch_frame(rng: np.random.Generator) -> None:
    h = 0.05 + rng.normal(scale=0.002, size=(200, 2))
    stance = np.ones((200, 2), bool)
    base = robust_ground_offset(h, stance)
    h2 = h.copy()
    h2[57, 1] = -0.5  # one glitch frame far below the floor
    assert robust_ground_offset(h2, stance) == pytest.approx(base, abs=1e-3)
    assert abs(base - 0.05) < 0.005
    assert np.min(h2) == -0.5  # the global minimum (upstream) would have moved the clip by 0.55 m


def test_ground_offset_uses_stance_only_and_sole_offset() -> None:
    h = np.full((100, 2), 0.3)  # swing: high
    stance = np.zeros((100, 2), bool)
    stance[::2, 0] = True
    h[::2, 0] = 0.02
    assert robust_ground_offset(h, stance) == pytest.approx(0.02)
    assert robust_ground_offset(h, stance, sole_offset_m=0.02) == pytest.approx(0.0)


def test_ground_offset_fallbacks_and_errors() -> None:
    h = np.stack((np.linspace(0.0, 0.2, 50), np.linspace(0.2, 0.0, 50)), axis=1)
    lowest = np.minimum(h[:, 0], h[:, 1])
    for st in (None, np.zeros((50, 2), bool)):
        assert robust_ground_offset(h, st, percentile=50) == pytest.approx(np.percentile(lowest, 50))
    h_nan = h.copy()
    h_nan[3, 0] = np.nan
    assert np.isfinite(robust_ground_offset(h_nan, None))
    with pytest.raises(InvalidMotion, match="no finite"):
        robust_ground_offset(np.full((5, 2), np.nan))
    with pytest.raises(InvalidMotion, match="percentile"):
        robust_ground_offset(h, None, percentile=150)
