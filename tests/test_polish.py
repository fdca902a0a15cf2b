"""Gauss–Newton polish: the fast blockwise step equals a dense reference step; it converges on reachable targets;
it stays inside the limits; it handles slide joints and a moving root keypoint."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from _robot_stub import RobotStub

from gbc_mj.errors import ConfigError
from gbc_mj.retarget.api import keypoint_errors, robot_keypoints_rel
from gbc_mj.retarget.polish import PolishConfig, cholesky_solve, polish
from gbc_mj.retarget.torch_fk import robot_fk


def _inside(robot, rng: np.random.Generator, frames: int, share: float = 0.6) -> np.ndarray:
    lim = np.asarray(robot.joint_limits)
    mid, half = lim.mean(1), share * (lim[:, 1] - lim[:, 0]) / 2
    return mid + half * rng.uniform(-1, 1, size=(frames, lim.shape[0]))


def _dense_reference_step(robot, q: np.ndarray, targets: np.ndarray, damping: float) -> np.ndarray:
    """One damped Gauss–Newton step with the torch FK's dense Jacobian and a full solve, frame by frame."""
    fk = robot_fk(robot)
    w = torch.as_tensor(np.array(robot.mapping_weights, np.float64))
    lim = np.asarray(robot.joint_limits)
    out = []
    for qi, ti in zip(q, targets, strict=True):
        kp, jac = fk.keypoints_and_jacobian(torch.as_tensor(qi[None]))
        r = ((kp - kp[:, :1]) - torch.as_tensor(ti[None]))[0]  # (K, 3)
        jr = (jac - jac[:, :1])[0]  # (K, 3, N)
        h = torch.einsum("k,kci,kcj->ij", w, jr, jr) + damping * torch.eye(jr.shape[-1], dtype=torch.float64)
        g = torch.einsum("k,kci,kc->i", w, jr, r)
        out.append(qi + torch.linalg.solve(h, -g).numpy())
    return np.clip(np.asarray(out), lim[:, 0], lim[:, 1])


def test_fast_step_equals_dense_reference(g1, rng) -> None:
    q_true = _inside(g1, rng, 12)
    targets = robot_keypoints_rel(g1, q_true)
    q0 = np.clip(q_true + rng.normal(0, 0.15, q_true.shape), *np.asarray(g1.joint_limits).T)
    fast = polish(g1, q0, targets, PolishConfig(steps=1, damping=1e-3))
    ref = _dense_reference_step(g1, q0, targets, 1e-3)
    assert np.abs(fast - ref).max() < 2e-4  # [rad]: float32 arithmetic in the fast path


def test_converges_on_reachable_targets_and_batches_agree(g1, rng) -> None:
    q_true = _inside(g1, rng, 40, share=0.4)
    targets = robot_keypoints_rel(g1, q_true)
    q0 = np.clip(q_true + rng.normal(0, 0.1, q_true.shape), *np.asarray(g1.joint_limits).T)
    e0 = keypoint_errors(g1, q0, targets).mean()
    e1 = keypoint_errors(g1, polish(g1, q0, targets), targets).mean()
    q3 = polish(g1, q0, targets, PolishConfig(steps=3))
    e3 = keypoint_errors(g1, q3, targets).mean()
    assert e1 < 0.3 * e0 and e3 < 0.05 * e0 and e3 < 1e-3  # [m]
    small = polish(g1, q0, targets, PolishConfig(steps=3, batch_frames=7))
    assert np.abs(small - q3).max() < 1e-5  # float32 sums group differently per batch size


def test_output_inside_limits_and_zero_steps_is_identity(g1, rng) -> None:
    lim = np.asarray(g1.joint_limits)
    q0 = _inside(g1, rng, 10, share=0.98)
    far = robot_keypoints_rel(g1, q0) * 3.0  # unreachable: pulls joints into their stops
    q = polish(g1, q0, far, PolishConfig(steps=3))
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    assert np.array_equal(polish(g1, q0, far, PolishConfig(steps=0)), np.clip(q0, lim[:, 0], lim[:, 1]))


def test_bad_shapes_and_config() -> None:
    with pytest.raises(ConfigError):
        PolishConfig(steps=-1)
    with pytest.raises(ConfigError):
        PolishConfig(damping=0.0)
    with pytest.raises(ConfigError):
        PolishConfig(batch_frames=0)


def test_shape_mismatch_is_reported(g1) -> None:
    with pytest.raises(ValueError, match="do not match robot"):
        polish(g1, np.zeros((3, 5)), np.zeros((3, 2, 3)))


_CHAIN = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <freejoint/>
      <geom type="sphere" size="0.05"/>
      <body name="a" pos="0 0 0.1">
        <joint name="j0" type="hinge" axis="0 1 0" range="-1 1"/>
        <geom type="sphere" size="0.03"/>
        <body name="b" pos="0.3 0 0">
          <joint name="s1" type="slide" axis="1 0 0" range="-0.2 0.2"/>
          <geom type="sphere" size="0.03"/>
          <body name="c" pos="0.3 0 0">
            <joint name="j2" type="hinge" axis="0 0 1" range="-1.5 1.5"/>
            <joint name="j3" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
            <geom type="sphere" size="0.03"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _chain_robot():
    """A robot-like object whose keypoint 0 moves with a hinge (the residual is relative to a moving point) and
    that has a slide joint: the general branches of the polish."""
    model = mujoco.MjModel.from_xml_string(_CHAIN)
    names = ["j0", "s1", "j2", "j3"]
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    body = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("a", "b", "c")}
    ns = RobotStub(
        name="chain", model=model, model_hash="test-polish-chain", dof_names=tuple(names),
        qpos_adr=np.array([model.jnt_qposadr[j] for j in jids]), root_qpos_adr=0,
        joint_limits=np.array([model.jnt_range[j] for j in jids]),
        mapping_body_ids=np.array([body["a"], body["b"], body["c"], body["c"]]),
        mapping_offsets=np.array([[0.1, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [0.2, 0.1, 0]]),
        mapping_weights=np.array([1.0, 1.0, 1.0, 2.0]))
    return ns


def test_slide_joint_and_moving_root_keypoint(rng) -> None:
    robot = _chain_robot()
    fk = robot_fk(robot)
    q_true = np.array([[0.3, 0.1, -0.5, 0.4], [-0.2, -0.05, 0.8, -0.3], [0.6, 0.15, 0.2, 1.0]])
    kp = fk.keypoints(torch.as_tensor(q_true)).numpy()
    targets = kp - kp[:, :1]
    q0 = q_true + rng.normal(0, 0.05, q_true.shape)
    fast = polish(robot, q0, targets, PolishConfig(steps=1))
    ref = _dense_reference_step(robot, q0, targets, PolishConfig().damping)
    assert np.abs(fast - ref).max() < 1e-4
    q = polish(robot, q0, targets, PolishConfig(steps=6))
    kq = fk.keypoints(torch.as_tensor(q)).numpy()
    assert np.abs((kq - kq[:, :1]) - targets).max() < 1e-4  # [m]


def test_cholesky_solve_matches_linalg(rng) -> None:
    n, b = 9, 50
    a = torch.as_tensor(rng.normal(size=(b, 2 * n, n)))
    h = a.transpose(1, 2) @ a + 1e-3 * torch.eye(n, dtype=torch.float64)
    g = torch.as_tensor(rng.normal(size=(b, n)))
    x = cholesky_solve(h.permute(1, 2, 0).contiguous(), g.T.contiguous()).T
    assert torch.allclose(x, torch.linalg.solve(h, g), atol=1e-9)
