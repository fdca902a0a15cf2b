"""postprocess() and the spec-compatible TrackingDataPostProcess."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
from _post_fixtures import walking_motion

from gbc_mj.derivatives import derive_kinematics
from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.post.filters import FilterConfig, filt
from gbc_mj.post.process import PostConfig, TrackingDataPostProcess, min_frames, postprocess, repair_nans
from gbc_mj.transforms import QUAT_SMPL_TO_ROBOT, quat_mul, quat_to_rotvec, rotvec_to_quat, yaw_of_quat


@dataclass(frozen=True)
class Robot:
    dof_names: tuple[str, ...]
    joint_limits: np.ndarray


def test_postprocess_filters_clamps_normalises() -> None:
    m = walking_motion(t=150)
    q = m.joint_pos.copy()
    q[70, 2] += 1.0  # glitch
    m = m.replace(joint_pos=q)
    lim = np.tile([-0.35, 0.35], (6, 1))
    out = postprocess(m, Robot(m.dof_names, lim), PostConfig())
    assert out.joint_pos.max() <= 0.35 and out.joint_pos.min() >= -0.35
    assert abs(out.joint_pos[70, 2] - m.joint_pos[69, 2]) < 0.1  # glitch removed by Hampel
    np.testing.assert_allclose(out.root_pos_w[0, :2], 0.0, atol=1e-12)
    assert yaw_of_quat(out.root_quat_w[0]) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out.root_quat_w, axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(out.joint_pos_raw, m.joint_pos_raw)
    assert out.meta["post"]["hampel_outliers"] >= 1 and out.meta["post"]["clamped_frame_fraction"] > 0
    # Each signal filtered exactly once: equal to one application of the filters, not two.
    q1, _ = filt(m.joint_pos, m.dt, FilterConfig())
    np.testing.assert_allclose(out.joint_pos, np.clip(q1, -0.35, 0.35))
    k = derive_kinematics(out)
    assert np.isfinite(k.lin_vel_b).all()


def test_postprocess_rejects_short_and_mismatched() -> None:
    m = walking_motion(t=200)
    assert min_frames(0.02) == 50
    with pytest.raises(InvalidMotion, match="shorter than the 50 frames"):
        postprocess(m.replace(**{k: getattr(m, k)[:30] for k in ("joint_pos", "joint_pos_raw", "root_pos_w",
                                                                 "root_quat_w", "human_pose_aa", "foot_contact",
                                                                 "foot_contact_sim", "keypoint_error_m")}))
    with pytest.raises(ConfigError, match="dof_names"):
        postprocess(m, Robot(("a",) * 6, np.zeros((6, 2))))
    with pytest.raises(ConfigError, match="root_smoothing"):
        PostConfig(root_smoothing="mean")


def test_repair_nans() -> None:
    x = np.arange(20.0)[:, None] * [1.0, 2.0]
    y = x.copy()
    y[5:8, 1] = np.nan
    y[0] = np.nan
    fixed, n = repair_nans(y, 5, name="actions")
    np.testing.assert_allclose(fixed[1:], x[1:])
    assert n == 4 and fixed[0, 0] == 1.0  # end gap: nearest good frame
    y[10:17] = np.nan
    with pytest.raises(InvalidMotion, match="actions: 7 consecutive non-finite frames from frame 10"):
        repair_nans(y, 5, name="actions")
    with pytest.raises(InvalidMotion, match="every frame"):
        repair_nans(np.full((4, 2), np.nan))


def test_tracking_post_process_torch_api() -> None:
    pp = TrackingDataPostProcess(FilterConfig(), fps=50.0).to("cpu")
    t = torch.linspace(0, 2, 101, dtype=torch.float32)
    seq = torch.stack((torch.sin(3 * t), t), dim=1)
    seq0 = seq.clone()
    out = pp.filt(seq)
    assert torch.equal(seq, seq0) and out.dtype == torch.float32 and out.shape == seq.shape  # no ε, no in-place
    assert torch.allclose(out[:, 1], seq[:, 1], atol=1e-5)  # ramp kept exactly (no normalisation / clamp)
    assert pp.filt(seq, use_padding=False).shape == seq.shape  # C2
    # adjust_root_orient: R_robot = R_amass · R_cᵀ (an AMASS upright body becomes the identity robot base).
    amass = quat_to_rotvec(np.tile(QUAT_SMPL_TO_ROBOT, (60, 1)))
    robot = pp.adjust_root_orient(torch.as_tensor(amass))
    assert torch.allclose(robot, torch.zeros_like(robot), atol=1e-9)
    # Velocities: a ramp with a fixed heading.
    yaw = 0.5
    rv = np.tile([0, 0, yaw], (60, 1))
    trans = np.arange(60)[:, None] * 0.02 * np.array([1.0, 0.0, 0.0])
    lv = pp.calc_lin_vel(trans, rv, 50.0)
    np.testing.assert_allclose(lv, np.tile([np.cos(yaw), -np.sin(yaw), 0], (60, 1)), atol=1e-12)
    spin = np.stack((0 * t.numpy()[:60], 0 * t.numpy()[:60], 1.5 * np.arange(60) * 0.02), axis=1)
    np.testing.assert_allclose(pp.calc_ang_vel(spin, 50.0), np.tile([0, 0, 1.5], (60, 1)), atol=1e-9)
    np.testing.assert_allclose(pp.calc_actions_vel(trans, 50.0)[:, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(pp.calc_project_gravity(rv), np.tile([0, 0, -1.0], (60, 1)), atol=1e-12)
    # Initial pose: tilted frame 0 still gets exactly zero heading.
    rv0 = quat_to_rotvec(quat_mul(rotvec_to_quat(np.array([0, 0, 2.0])), rotvec_to_quat(np.array([0.3, 0.2, 0]))))
    tr, rot = pp.transform_for_intial_pose(trans + 1.0, np.tile(rv0, (60, 1)))
    np.testing.assert_allclose(tr[0], [0, 0, 1.0], atol=1e-12)
    assert yaw_of_quat(rotvec_to_quat(rot[0])) == pytest.approx(0.0, abs=1e-12)


def test_tracking_post_process_call() -> None:
    m = walking_motion(t=120)
    pp = TrackingDataPostProcess(PostConfig(), fps=50.0)
    d = {"trans": torch.as_tensor(m.root_pos_w.copy(), dtype=torch.float32),
         "root_orient": torch.as_tensor(quat_to_rotvec(m.root_quat_w), dtype=torch.float32),
         "actions": torch.as_tensor(m.joint_pos.copy(), dtype=torch.float32), "fps": 50.0, "title": "x"}
    d["actions"][10, 0] = float("nan")  # a one-frame gap is repaired
    out = pp(d, filter_pose=True)
    for k in ("lin_vel", "lin_vel_orig", "ang_vel", "ang_vel_world", "actions_vel", "project_gravity"):
        assert out[k].shape[0] == 120 and torch.isfinite(out[k]).all(), k
    assert torch.isnan(d["actions"][10, 0])  # the caller's dict is not modified
    assert torch.allclose(out["trans"][0, :2], torch.zeros(2), atol=1e-6)
