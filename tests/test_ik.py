"""IK reference: recovers known poses, respects joint and velocity limits, warm starts; the shape fit."""

from __future__ import annotations

import numpy as np
import torch

from gbc_mj.human.body_model import BodyModel
from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.load.amass import motion_from_arrays
from gbc_mj.retarget.api import keypoint_error_stats, retarget
from gbc_mj.retarget.fit import arms_down_pose, fit_skeleton
from gbc_mj.retarget.ik import IKConfig, solve_ik, velocity_project
from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.samples import DEFAULT_SPECS, sample_clips
from gbc_mj.transforms import quat_to_mat


def _rel_keypoints(fk: TorchFK, q: np.ndarray) -> np.ndarray:
    kp = fk.keypoints(torch.as_tensor(q)).numpy()
    return kp - kp[:, :1]


def test_ik_reproduces_reachable_targets(g1) -> None:
    fk = TorchFK(g1, torch.float64)
    lim = np.asarray(g1.joint_limits)
    rng = np.random.default_rng(0)
    # a smooth random trajectory inside the limits (reachable by construction)
    t = np.linspace(0, 2, 60)[:, None]
    mid, half = lim.mean(1), 0.3 * (lim[:, 1] - lim[:, 0]) / 2
    q_true = np.clip(mid + half * np.sin(2 * t + rng.uniform(0, 6, size=lim.shape[0])), lim[:, 0], lim[:, 1])
    tgt = _rel_keypoints(fk, q_true)
    q = solve_ik(fk, tgt, weights=np.asarray(g1.mapping_weights), joint_limits=lim, dt=1 / 30,
                 default_pose=np.asarray(g1.default_joint_pos), cfg=IKConfig(segment_frames=20))
    err = np.linalg.norm(_rel_keypoints(fk, q) - tgt, axis=-1)
    assert err.mean() < 0.005 and np.percentile(err, 95) < 0.02  # [m]
    assert np.all(q >= lim[:, 0] - 1e-12) and np.all(q <= lim[:, 1] + 1e-12)


def test_ik_respects_limits_for_unreachable_targets(g1) -> None:
    fk = TorchFK(g1, torch.float64)
    lim = np.asarray(g1.joint_limits)
    tgt = _rel_keypoints(fk, np.zeros((10, g1.num_dofs))) * 1.8  # far too big a body: limits must hold
    q = solve_ik(fk, tgt, weights=np.asarray(g1.mapping_weights), joint_limits=lim)
    assert np.all(q >= lim[:, 0] - 1e-12) and np.all(q <= lim[:, 1] + 1e-12)
    assert np.isfinite(q).all()


def test_ik_enforces_velocity_limits(g1) -> None:
    fk = TorchFK(g1, torch.float64)
    lim = np.asarray(g1.joint_limits)
    q_a = np.asarray(g1.default_joint_pos)
    q_b = np.clip(q_a + 0.8, lim[:, 0], lim[:, 1])
    q_true = np.stack([q_a] * 10 + [q_b] * 10)  # a jump between frame 9 and 10
    tgt = _rel_keypoints(fk, q_true)
    vel = np.full(g1.num_dofs, 5.0)  # [rad/s]
    dt = 0.02
    q = solve_ik(fk, tgt, weights=np.asarray(g1.mapping_weights), joint_limits=lim, velocity_limits=vel, dt=dt,
                 default_pose=q_a, cfg=IKConfig(segment_frames=7))
    assert np.all(np.abs(np.diff(q, axis=0)) <= vel * dt + 1e-9)


def test_velocity_project_is_a_projection() -> None:
    lim = np.array([[-1.0, 1.0], [-1.0, 1.0]])
    q = np.array([[0.0, 0.0], [0.5, -0.05], [0.5, -0.1], [0.52, 2.0]])
    out = velocity_project(q, np.array([1.0, np.nan]), 0.1, lim)
    assert np.all(np.abs(np.diff(out[:, 0])) <= 0.1 + 1e-12)
    assert np.allclose(out[:, 1], [0.0, -0.05, -0.1, 1.0])  # unbounded velocity: only the joint limit applies
    assert np.allclose(velocity_project(out, np.array([1.0, np.nan]), 0.1, lim), out)  # idempotent


def test_shape_fit_scale_and_proportions(g1) -> None:
    sk = builtin_skeleton()
    pose = arms_down_pose(sk)
    assert np.allclose(pose[15], [0, 0, -np.pi / 2]) and np.allclose(pose[16], [0, 0, np.pi / 2])  # T-pose
    fit = fit_skeleton(g1, sk)
    assert 0.6 < fit.scale < 1.0 and 0.6 < fit.trans_scale < 1.0  # G1 (1.3 m) is smaller than 1.70 m
    legs_and_torso = [k for k, h in enumerate(g1.mapping_human_idx) if h not in (18, 19, 20, 21)]
    assert fit.residual_m[legs_and_torso].max() < 0.01  # the structure matches after the proportion fit
    plain = fit_skeleton(g1, sk, proportions=False)
    assert plain.residual_m[legs_and_torso].mean() > 3 * fit.residual_m[legs_and_torso].mean()
    # a bigger human gets a smaller scale, the fitted skeleton is the same up to that scale
    big = fit_skeleton(g1, builtin_skeleton(2.0))
    assert np.isclose(big.scale * 2.0, fit.scale * 1.70, rtol=1e-6)


def test_retarget_ik_api(g1) -> None:
    arrays = sample_clips(fps=30.0, specs=[s for s in DEFAULT_SPECS if s.name == "walk"])["walk"]
    m = motion_from_arrays(arrays, source_path="walk_poses.npz", target_fps=30.0)
    rm = retarget(g1, m, method="ik")
    lim = np.asarray(g1.joint_limits)
    assert rm.joint_pos.shape == (m.num_frames, g1.num_dofs)
    assert np.all(rm.joint_pos >= lim[:, 0]) and np.all(rm.joint_pos <= lim[:, 1])
    stats = keypoint_error_stats(rm.keypoint_error_m)
    assert stats["mean"] < 1.5 and stats["max"] >= stats["p95"] >= stats["median"]  # [cm]
    assert np.allclose(rm.keypoint_error_m[:, 0], 0.0)
    # root: height scaled from the human pelvis, orientation R_pelvis · R_cᵀ is upright for a walking human
    assert 0.5 < rm.root_pos_w[:, 2].mean() < 0.9
    assert np.all(np.abs(np.linalg.norm(rm.root_quat_w, axis=1) - 1) < 1e-9)

    up = quat_to_mat(rm.root_quat_w)[:, :, 2]
    assert np.all(up[:, 2] > 0.9)


def test_shape_fit_recovers_betas(g1) -> None:
    sk = builtin_skeleton()
    target = fit_skeleton(g1, sk)  # proportion-fitted skeleton: matches the robot's structure exactly
    exact = target.skeleton.rest_joints_smpl - sk.rest_joints_smpl
    rng = np.random.default_rng(0)
    dirs = np.concatenate((exact[..., None], rng.normal(scale=0.01, size=(22, 3, 3))), axis=-1)  # (22, 3, 4)
    # a body model whose 22 "vertices" are the joints themselves (identity regressor): rest joints linear in β
    model = BodyModel(sk.rest_joints_smpl.copy(), dirs, np.eye(22), sk.parents, "linear.npz")
    fit = fit_skeleton(g1, sk, body_model=model, proportions=False, beta_ridge=1e-8)
    plain = fit_skeleton(g1, sk, proportions=False)
    assert fit.betas is not None and fit.betas.shape == (4,) and np.isfinite(fit.betas).all()
    assert fit.betas[0] > 0.5  # mostly along the direction that makes the body robot-like
    legs_and_torso = [k for k, h in enumerate(g1.mapping_human_idx) if h not in (18, 19, 20, 21)]
    assert fit.residual_m[legs_and_torso].mean() < 0.5 * plain.residual_m[legs_and_torso].mean()
    assert fit.skeleton.name == "model:linear.npz"
