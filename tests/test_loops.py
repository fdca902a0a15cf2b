"""Loop closure: the fast search against a slow reference loop, and cycle extension."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _post_fixtures import walking_motion

from gbc_mj.derivatives import angular_velocity_world, finite_difference
from gbc_mj.post.loops import LoopConfig, extend_cycle, find_cyclic_subseq
from gbc_mj.transforms import quat_angle_between, yaw_of_quat


def _slow(a: np.ndarray, ratio: float, tol: float, v: np.ndarray | None = None,
          vtol: float | None = None) -> tuple[int, int] | None:
    t = a.shape[0]
    min_gap = max(1, math.ceil(ratio * t - 1e-9))
    best = None
    for s in range(t):
        for e in range(t - 1, s + min_gap - 1, -1):
            ok = np.linalg.norm(a[s] - a[e]) <= tol
            if ok and v is not None:
                ok = np.linalg.norm(v[s] - v[e]) <= vtol
            if ok:
                if best is None or e - s > best[1] - best[0]:
                    best = (s, e)
                break
    return best


@pytest.mark.parametrize("seed", range(6))
def test_matches_slow_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = int(rng.integers(40, 160))
    time = np.arange(t) * 0.02
    a = 0.3 * np.sin(2 * np.pi * time[:, None] / rng.uniform(0.4, 1.5) + rng.uniform(0, 6, 5))
    a += np.cumsum(rng.normal(scale=0.01, size=a.shape), axis=0)
    v = np.stack((1 + 0.5 * np.sin(5 * time), 0 * time, 0 * time), axis=1)
    for ratio in (0.0, 0.2, 0.5):
        for block, dec in ((7, 3), (512, 4), (1, 1)):
            cfg = LoopConfig(min_subseq_ratio=ratio, block_rows=block, decimate=dec)
            assert find_cyclic_subseq(a, 0.02, cfg) == _slow(a, ratio, 0.15)
            assert find_cyclic_subseq(a, 0.02, cfg, root_lin_vel_w=v) == _slow(a, ratio, 0.15, v, 0.3)


def test_interfaces_argument_order_and_static_clip() -> None:
    a = np.zeros((300, 4))  # all-static: upstream's O(T²) case; the whole clip is one loop
    assert find_cyclic_subseq(a, 0.02, LoopConfig()) == (0, 299)
    v = np.zeros((300, 3))
    assert find_cyclic_subseq(a, v, 0.02, LoopConfig()) == (0, 299)  # docs/interfaces.md order


def test_no_loop_and_min_ratio() -> None:
    a = np.linspace(0, 10, 100)[:, None] * np.ones((1, 3))  # monotonic: no two frames within 0.15 far apart
    assert find_cyclic_subseq(a, 0.02, LoopConfig(min_subseq_ratio=0.2)) is None
    t = np.arange(100) * 0.02
    b = np.sin(2 * np.pi * t / 0.5)[:, None]  # period 25 frames
    assert find_cyclic_subseq(b, 0.02, LoopConfig(min_subseq_ratio=0.5)) == (0, 88) == _slow(b, 0.5, 0.15)
    assert find_cyclic_subseq(b, 0.02, LoopConfig(min_subseq_ratio=0.9)) is None  # 88 < 0.9·T: rejected (D3)
    assert find_cyclic_subseq(b[:3], 0.02, LoopConfig(min_subseq_ratio=1.0)) is None


def test_root_velocity_gate_rejects_stop_to_stride() -> None:
    t = np.arange(200) * 0.02
    a = np.sin(2 * np.pi * t)[:, None] * np.ones((1, 3))
    v = np.zeros((200, 3))
    v[100:, 0] = 1.0  # stands still, then walks
    span = find_cyclic_subseq(a, 0.02, LoopConfig(min_subseq_ratio=0.6), root_lin_vel_w=v)
    assert span is None
    assert find_cyclic_subseq(a, 0.02, LoopConfig(min_subseq_ratio=0.6)) is not None


def test_extend_cycle_lengths_seams_and_anchoring() -> None:
    m = walking_motion(t=120, period_s=1.0)  # 50-frame period
    span = (10, 60)
    out = extend_cycle(m, span, min_frames=400, blend_frames=5)
    assert out.num_frames >= 400 and (out.num_frames - 1 - 10) % 50 == 0
    np.testing.assert_array_equal(out.joint_pos[:55], m.joint_pos[:55])  # before the blend window: untouched
    # Joints: every seam as smooth as the motion itself.
    dq = np.abs(np.diff(out.joint_pos, axis=0)).max()
    assert dq <= np.abs(np.diff(m.joint_pos, axis=0)).max() * 1.5
    # Root keeps moving forward (re-anchored), no jump at seams.
    v = finite_difference(out.root_pos_w, out.dt)
    v_in = finite_difference(m.root_pos_w, m.dt)
    assert np.linalg.norm(v, axis=1).max() < 1.5 * np.linalg.norm(v_in, axis=1).max()
    assert out.root_pos_w[-1, 0] - out.root_pos_w[0, 0] > 2.5 * (m.root_pos_w[60, 0] - m.root_pos_w[10, 0])
    w = angular_velocity_world(out.root_quat_w, out.dt)
    w_in = angular_velocity_world(m.root_quat_w, m.dt)
    assert np.linalg.norm(w, axis=1).max() < 1.5 * np.linalg.norm(w_in, axis=1).max() + 0.05
    # Heading keeps turning by the cycle's heading change each cycle.
    dpsi = yaw_of_quat(m.root_quat_w[60]) - yaw_of_quat(m.root_quat_w[10])
    got = yaw_of_quat(out.root_quat_w[110]) - yaw_of_quat(out.root_quat_w[60])
    assert got == pytest.approx(dpsi, abs=1e-6)
    assert out.foot_contact is not None and out.foot_contact.shape == (out.num_frames, 2)
    assert quat_angle_between(out.root_quat_w[:50], m.root_quat_w[:50]).max() < 1e-6
    assert out.meta["extended"]["cycles"] == math.ceil((400 - 1 - 10) / 50)
    assert extend_cycle(m, span, min_frames=50) is m  # already long enough
