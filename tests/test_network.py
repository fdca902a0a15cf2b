"""PoseTransformer: limits by construction, a short training run that learns, mirror consistency."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.load.amass import motion_from_arrays
from gbc_mj.retarget.api import default_checkpoint, keypoint_error_stats, keypoint_errors, load_network
from gbc_mj.retarget.fit import fit_skeleton, human_keypoints_robot_frame
from gbc_mj.retarget.ik import solve_ik
from gbc_mj.retarget.network import NetConfig, PoseTransformer, axis_angle_to_mat, finite_limits, predict
from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.retarget.train import TrainConfig, mirror_human_pose, train_network
from gbc_mj.samples import sample_clips, varied_specs
from gbc_mj.transforms import rotvec_to_mat


def test_outputs_inside_limits_by_construction() -> None:
    lim = np.array([[-0.5, 0.3], [0.0, 2.0], [-3.0, -1.0]])
    net = PoseTransformer(lim, NetConfig(num_tokens=4, d_model=16, num_heads=2, dim_ff=16, head_hidden=0))
    with torch.no_grad():
        net.head[-1].weight.mul_(1e4)  # drive the logits far into saturation
    x = torch.randn(4096, 63) * 5.0
    q = predict(net, x.numpy())
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    assert (q[:, 0] < -0.49).any() and (q[:, 0] > 0.29).any()  # both ends are reachable


def test_initial_output_is_the_init_pose() -> None:
    lim = np.array([[-1.0, 1.0], [0.0, 2.0]])
    net = PoseTransformer(lim, NetConfig(num_tokens=4, d_model=16, num_heads=2, dim_ff=16), init_pose=[0.3, 1.5])
    with torch.no_grad():
        net.head[-1].weight.zero_()
    q = predict(net, np.zeros((3, 63)))
    assert np.allclose(q, [[0.3, 1.5]] * 3, atol=1e-5)


def test_axis_angle_to_mat_matches_transforms() -> None:
    r = np.random.default_rng(0).normal(size=(64, 3)) * np.array([[1.0], [1e-5], [3.0], [0.5]] * 16)
    ours = axis_angle_to_mat(torch.as_tensor(r)).numpy()
    assert np.allclose(ours, rotvec_to_mat(r), atol=1e-9)


def test_finite_limits_replaces_unbounded() -> None:
    lim = finite_limits(np.array([[-np.inf, np.inf], [0.0, 1.0], [1.0, 1.0]]))
    assert np.all(np.isfinite(lim)) and np.all(lim[:, 1] > lim[:, 0]) and np.allclose(lim[1], [0.0, 1.0])


def _generated_clips(n: int, seed: int):
    arrays = sample_clips(fps=25.0, seed=seed, specs=varied_specs(n, seed=seed))
    return [motion_from_arrays(a, source_path=f"{k}.npz", target_fps=25.0) for k, a in arrays.items()]


def test_tiny_network_learns_and_beats_zero_pose(g1) -> None:
    clips = _generated_clips(4, seed=3)
    cfg = TrainConfig(epochs=40, batch_size=256, lr=5e-3, augment_factor=0.3, progress=False, seed=0,
                      net=NetConfig(num_tokens=8, d_model=24, num_heads=2, dim_ff=48, head_hidden=32))
    res = train_network(g1, clips, cfg)
    assert res.train_clips == 3 and res.val_clips == 1
    assert res.losses[-1] < 0.5 * res.initial_loss and res.losses[-1] < res.losses[0]
    # the held-out clip: better than standing still at the zero pose
    val = [clips[i] for i in range(4) if clips[i].source_path in res.meta["train"]["val_clips"]][0]
    fit = fit_skeleton(g1, builtin_skeleton())
    tgt = human_keypoints_robot_frame(val.pose_body_aa, fit.skeleton, g1.mapping_human_idx, fit.scale)
    zero = keypoint_error_stats(keypoint_errors(g1, np.zeros((val.num_frames, g1.num_dofs)), tgt))
    assert res.val_keypoint_error_cm["mean"] < 0.8 * zero["mean"]
    assert np.isclose(res.val_keypoint_error_cm["mean"],
                      keypoint_error_stats(keypoint_errors(g1, predict(res.net, val.pose_body_aa.reshape(-1, 63)),
                                                           tgt))["mean"])


def test_distillation_pulls_the_network_towards_ik_labels(g1) -> None:
    clips = _generated_clips(2, seed=11)
    net_cfg = NetConfig(num_tokens=4, d_model=16, num_heads=2, dim_ff=32, head_hidden=32)
    base = dict(epochs=30, batch_size=128, lr=5e-3, augment_factor=0.0, mirror_data=False, progress=False, seed=0,
                net=net_cfg)
    plain = train_network(g1, clips, TrainConfig(**base))
    dist = train_network(g1, clips, TrainConfig(**base, distill_weight=10.0))
    train = [c for c in clips if c.source_path in dist.meta["train"]["train_clips"]][0]
    fit = fit_skeleton(g1, builtin_skeleton())
    tgt = human_keypoints_robot_frame(train.pose_body_aa, fit.skeleton, g1.mapping_human_idx, fit.scale)
    labels = solve_ik(TorchFK(g1, torch.float64), tgt, weights=np.asarray(g1.mapping_weights),
                      joint_limits=np.asarray(g1.joint_limits), default_pose=g1.default_joint_pos)
    x = train.pose_body_aa.reshape(-1, 63)

    def mse(res) -> float:
        return float(np.mean((predict(res.net, x) - labels) ** 2))

    assert mse(dist) < 0.8 * mse(plain)  # measured 0.74


def test_training_is_deterministic(g1) -> None:
    clips = _generated_clips(2, seed=5)
    cfg = TrainConfig(epochs=1, batch_size=256, augment_factor=0.2, progress=False, seed=7,
                      net=NetConfig(num_tokens=4, d_model=16, num_heads=2, dim_ff=16, head_hidden=16))
    a = train_network(g1, clips, cfg)
    b = train_network(g1, clips, cfg)
    for (ka, va), (kb, vb) in zip(a.net.state_dict().items(), b.net.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(va, vb)


def test_shipped_network_is_mirror_consistent(g1) -> None:
    try:
        net, _ = load_network(g1, default_checkpoint(g1))
    except Exception:
        pytest.skip("no shipped g1 checkpoint yet")
    clips = _generated_clips(3, seed=11)
    x = np.concatenate([c.pose_body_aa for c in clips])
    q = predict(net, x.reshape(-1, 63))
    qm = predict(net, mirror_human_pose(x).reshape(-1, 63))
    back = g1.mirror.apply(qm)
    assert np.mean(np.abs(q - back)) < 0.02  # [rad] mean over all joints and frames (shipped: ~0.005)
    # the mirror rules themselves are an involution
    assert np.allclose(g1.mirror.apply(g1.mirror.apply(q)), q)


def test_mirror_human_pose_is_an_involution() -> None:
    x = np.random.default_rng(0).normal(size=(5, 21, 3))
    assert np.allclose(mirror_human_pose(mirror_human_pose(x)), x)
    xt = torch.as_tensor(x)
    assert np.allclose(mirror_human_pose(xt).numpy(), mirror_human_pose(x))


def test_fast_predict_matches_the_module_forward(g1) -> None:
    """predict() runs a hand-written eval path of the encoder; it must agree with the module's own forward."""
    net, _ = load_network(g1, None)
    x = np.random.default_rng(0).normal(scale=0.4, size=(257, 63))
    with torch.inference_mode():
        ref = net(torch.as_tensor(x, dtype=torch.float32)).double().numpy()
    # float32 round-off of two op orders, scaled by the joint spans (~5 rad) through the sigmoid: measured 1.1e-5
    # rad on the shipped G1 checkpoint (a real difference in the maths would show as 1e-2 and more)
    assert np.abs(predict(net, x) - ref).max() < 5e-5
