"""TorchFK against mj_kinematics (built-in robots, the shared Unitree URDFs, an inline MJCF) and its Jacobian."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import resolve_robot

BUILTIN = ("g1", "h1")

# A small tree with a slide joint, two hinges on one body, a non-identity body_quat and joint anchors.
INLINE_MJCF = """
<mujoco>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint name="root"/>
      <geom type="sphere" size="0.05"/>
      <body name="a" pos="0.1 0.2 -0.1" quat="0.9 0.1 0.3 -0.2">
        <joint name="a_x" type="hinge" axis="1 0 0" pos="0.01 0.02 0.03"/>
        <joint name="a_y" type="hinge" axis="0 1 1" pos="-0.02 0 0.01"/>
        <geom type="capsule" size="0.02" fromto="0 0 0 0 0 -0.3"/>
        <body name="b" pos="0 0 -0.3">
          <joint name="b_s" type="slide" axis="0.3 0 1" range="-0.1 0.1"/>
          <geom type="box" size="0.03 0.03 0.03"/>
          <body name="c" pos="0.05 0 -0.05" euler="0.3 0.2 0.1">
            <joint name="c_z" type="hinge" axis="0 0 1"/>
            <geom type="sphere" size="0.02"/>
          </body>
        </body>
      </body>
      <body name="d" pos="-0.1 0 0.2">
        <joint name="d_y" type="hinge" axis="0 1 0" range="-1 1"/>
        <geom type="sphere" size="0.02"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _check_against_mujoco(model: mujoco.MjModel, fk: TorchFK, qpos_adr: np.ndarray, lim: np.ndarray, *,
                          n: int, rng: np.random.Generator) -> float:
    lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.pi)
    hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.pi)
    q = rng.uniform(lo, hi, size=(n, len(lo)))
    rp = rng.normal(size=(n, 3))
    rq = rng.normal(size=(n, 4))
    rq /= np.linalg.norm(rq, axis=1, keepdims=True)
    has_free = fk.free_body is not None
    bp, br = fk.forward(torch.as_tensor(q), torch.as_tensor(rp) if has_free else None,
                        torch.as_tensor(rq) if has_free else None)
    bp, br = bp.numpy(), br.numpy()
    data = mujoco.MjData(model)
    worst = 0.0
    for i in range(n):
        if has_free:
            a = int(model.jnt_qposadr[model.body_jntadr[fk.free_body]])
            data.qpos[a:a + 3] = rp[i]
            data.qpos[a + 3:a + 7] = rq[i]
        data.qpos[qpos_adr] = q[i]
        mujoco.mj_kinematics(model, data)
        worst = max(worst, float(np.abs(data.xpos - bp[i]).max()))
        assert np.allclose(data.xmat.reshape(-1, 3, 3), br[i], atol=1e-9)
    return worst


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_robot_matches_mj_kinematics(name: str, request: pytest.FixtureRequest) -> None:
    robot = request.getfixturevalue(name)  # the session's g1 / h1 (conftest)
    fk = TorchFK(robot, torch.float64)
    err = _check_against_mujoco(robot.model, fk, np.asarray(robot.qpos_adr), np.asarray(robot.joint_limits),
                                n=1000, rng=np.random.default_rng(1))
    assert err <= 1e-5


@pytest.mark.parametrize("rel", ["unitree_h1/urdf/h1.urdf", "unitree_g1/g1_29dof_rev_1_0.urdf"])
def test_shared_urdf_matches_mj_kinematics(shared_dir, rel: str) -> None:
    robot = compile_robot(resolve_robot(str(shared_dir / "models" / rel)))
    fk = TorchFK(robot, torch.float64)
    err = _check_against_mujoco(robot.model, fk, np.asarray(robot.qpos_adr), np.asarray(robot.joint_limits),
                                n=1000, rng=np.random.default_rng(2))
    assert err <= 1e-5


def test_inline_mjcf_with_slide_and_multi_joint_body() -> None:
    model = mujoco.MjModel.from_xml_string(INLINE_MJCF)
    fk = TorchFK(model, torch.float64)
    assert fk.num_dofs == 5 and fk.free_body == 1
    adr = np.array([model.jnt_qposadr[j] for j in fk.dof_joint_ids])
    lim = np.tile([-2.0, 2.0], (5, 1))
    err = _check_against_mujoco(model, fk, adr, lim, n=300, rng=np.random.default_rng(3))
    assert err <= 1e-12


def test_no_root_means_origin_identity() -> None:
    model = mujoco.MjModel.from_xml_string(INLINE_MJCF)
    fk = TorchFK(model, torch.float64)
    bp, br = fk.forward(torch.zeros(2, fk.num_dofs, dtype=torch.float64))
    assert torch.allclose(bp[:, 1], torch.zeros(2, 3, dtype=torch.float64))
    assert torch.allclose(br[:, 1], torch.eye(3, dtype=torch.float64).expand(2, 3, 3))


def test_keypoint_jacobian_matches_finite_differences() -> None:
    model = mujoco.MjModel.from_xml_string(INLINE_MJCF)
    bodies = np.array([1, 2, 3, 4, 5])
    offsets = np.random.default_rng(4).normal(scale=0.05, size=(5, 3))
    fk = TorchFK(model, torch.float64, keypoint_bodies=bodies, keypoint_offsets=offsets)
    q = torch.as_tensor(np.random.default_rng(5).uniform(-1, 1, size=(3, fk.num_dofs)))
    kp, jac = fk.keypoints_and_jacobian(q)
    assert torch.allclose(kp, fk.keypoints(q))
    eps = 1e-6
    for j in range(fk.num_dofs):
        dq = torch.zeros_like(q)
        dq[:, j] = eps
        num = (fk.keypoints(q + dq) - fk.keypoints(q - dq)) / (2 * eps)
        assert torch.allclose(jac[..., j], num, atol=1e-7), j


def test_gradients_flow_through_forward(g1) -> None:
    robot = g1
    fk = TorchFK(robot, torch.float32)
    q = torch.zeros(4, robot.num_dofs, requires_grad=True)
    kp = fk.keypoints(q)
    kp[..., 2].sum().backward()
    assert q.grad is not None and torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0
