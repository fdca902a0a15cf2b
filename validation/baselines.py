"""Per-frame mink IK baselines for the retargeting benchmark (``validation/bench_retarget.py``); not a pipeline stage.

Two baselines, both per-frame differential IK with mink (``FrameTask``s, ``ConfigurationLimit``, ``solve_ik`` with
the daqp QP solver), warm-started from the previous frame, the root held at the origin of the robot base frame:

- :func:`mink_ik_per_frame` — our *lean* setup: one position-only task per mapping keypoint, LM damping 1e-3,
  dt 0.02 s, one solve loop of ≤ 10 steps until the summed position error improves < 1 mm. It converges in a few
  steps and runs at ~700 frames/s here, about 10× GMR's published 35–70 frames/s.
- :func:`gmr_ik_per_frame` — GMR's own configuration (facts from its ``motion_retarget.py`` and
  ``ik_configs/smplx_to_g1.json``): two task tables solved one after the other, each keypoint's body with a position
  *and an orientation* target, the table weights of the G1 configuration by role (root, feet, torso, the rest),
  task LM damping 1, ``solve_ik`` damping 0.5, dt = the model's time step, joint velocities limited to 3π rad/s,
  and per table one step plus up to 10 more while the task error falls by more than 1e-3. This is what the issue's
  35–70 frames/s figure measures.

Orientation targets (GMR takes them from the human joints with hand-tuned per-body offsets): the human joint's
global orientation times a constant offset that maps the arms-down human rest pose (the pose the shape fit matches to
the robot) onto the robot pose that the IK reference gives for it, so position and orientation targets agree there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch

from gbc_mj.human.fk import human_fk
from gbc_mj.retarget.fit import ROOT_ORIENT_ROBOT_AA, ShapeFit, human_keypoints_robot_frame
from gbc_mj.retarget.ik import solve_ik
from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.smpl_joints import BODY_JOINT_NAMES
from gbc_mj.transforms import mat_to_quat, quat_conj, quat_mul


def _keypoint_model(robot: Any) -> tuple[Any, list[str], list[int]]:
    """The robot's MJCF with one site per mapping keypoint (at its offset); (model, site names, qpos addresses)."""
    spec = mujoco.MjSpec.from_file(str(robot.mjcf_path))
    names = []
    for k, (b, off) in enumerate(zip(robot.mapping_body_ids, robot.mapping_offsets, strict=True)):
        bname = mujoco.mj_id2name(robot.model, mujoco.mjtObj.mjOBJ_BODY, int(b))
        spec.body(bname).add_site(name=f"_kp{k}", pos=[float(v) for v in off])
        names.append(f"_kp{k}")
    model = spec.compile()
    adr = [int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, d)]) for d in robot.dof_names]
    return model, names, adr


def _start_q(model: Any, adr: list[int], q_init: np.ndarray | None) -> np.ndarray:
    q = model.qpos0.copy()
    q[:3] = 0.0
    q[3:7] = (1.0, 0.0, 0.0, 0.0)
    if q_init is not None:
        q[adr] = q_init
    return q


def mink_ik_per_frame(robot: Any, targets: np.ndarray, *, max_iters: int = 10, tol: float = 1e-3,
                      dt: float = 0.02, solver: str = "daqp", q_init: np.ndarray | None = None) -> np.ndarray:
    """Lean per-frame mink IK: position-only keypoint tasks (see the module docstring).

    Args:
        robot: a ``CompiledRobot`` (its ``mjcf_path`` is reloaded with keypoint sites added).
        targets: (T, K, 3) [m] keypoints relative to keypoint 0, robot base frame; the root stays at the origin.
        max_iters: IK integrations per frame at most. tol: stop when the summed task error improves less [m].
        dt: integration step [s] of mink.
        solver: QP solver name for qpsolvers.
        q_init: (N,) starting joint angles.

    Returns:
        (T, N) joint angles [rad].
    """
    import mink  # noqa: PLC0415 - mink is optional (dev extra): only the baselines need it

    model, names, adr = _keypoint_model(robot)
    cfg = mink.Configuration(model)
    cfg.update(_start_q(model, adr, q_init))
    tasks = [mink.FrameTask(n, "site", position_cost=1.0, orientation_cost=0.0, lm_damping=1e-3) for n in names]
    # The root is held in place by a high-cost frame task on the root body.
    root_name = robot.model.body(int(robot.mapping_body_ids[0])).name
    root_task = mink.FrameTask(root_name, "body", position_cost=100.0, orientation_cost=100.0)
    root_task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.identity(), np.zeros(3)))
    limits = [mink.ConfigurationLimit(model)]
    tgt = np.asarray(targets, np.float64)
    out = np.zeros((tgt.shape[0], len(adr)))
    kp0 = cfg.data.site_xpos[model.site(names[0]).id].copy()
    for t in range(tgt.shape[0]):
        for k, task in enumerate(tasks):
            task.set_target(mink.SE3.from_translation(kp0 + tgt[t, k]))
        err = sum(float(np.linalg.norm(tk.compute_error(cfg))) for tk in tasks)
        for _ in range(max_iters):
            vel = mink.solve_ik(cfg, [root_task, *tasks], dt, solver, damping=1e-3, limits=limits)
            cfg.integrate_inplace(vel, dt)
            new = sum(float(np.linalg.norm(tk.compute_error(cfg))) for tk in tasks)
            if err - new < tol:
                break
            err = new
        out[t] = cfg.q[adr]
    return out


# ---------------------------------------------------------------------------------------------- GMR's setup

@dataclass(frozen=True)
class GmrWeights:
    """(position, orientation) task costs of GMR's two G1 tables, by keypoint role."""

    root: tuple[tuple[float, float], tuple[float, float]] = ((100.0, 10.0), (100.0, 5.0))
    feet: tuple[tuple[float, float], tuple[float, float]] = ((100.0, 10.0), (100.0, 50.0))  # GMR maps toes
    torso: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 10.0), (0.0, 10.0))
    other: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 10.0), (10.0, 5.0))


_FEET = ("L_Toe", "R_Toe")
_TORSO = ("Chest",)


def gmr_task_costs(robot: Any, weights: GmrWeights = GmrWeights()) -> np.ndarray:
    """(2, K, 2) (position, orientation) cost of each mapping keypoint in GMR's table 1 and table 2.

    A keypoint on a body that an earlier keypoint already orients (a toe point on the ankle body, the head point on
    the torso) gets no orientation cost: GMR has one task per body.
    """
    out = np.zeros((2, len(robot.mapping_human_idx), 2))
    oriented: set[int] = set()
    order = sorted(range(len(robot.mapping_human_idx)),
                   key=lambda k: (k != 0, BODY_JOINT_NAMES[int(robot.mapping_human_idx[k])] not in _FEET + _TORSO))
    for k in order:
        name = BODY_JOINT_NAMES[int(robot.mapping_human_idx[k])]
        role = weights.root if k == 0 else weights.feet if name in _FEET else weights.torso if name in _TORSO \
            else weights.other
        out[:, k] = role
        body = int(robot.mapping_body_ids[k])
        if body in oriented:
            out[:, k, 1] = 0.0
        oriented.add(body)
    return out


def gmr_targets(robot: Any, pose_body_aa: np.ndarray, fit: ShapeFit) -> tuple[np.ndarray, np.ndarray]:
    """Position and orientation targets of every mapping keypoint, robot base frame, root at the origin.

    Args:
        robot: the ``CompiledRobot``.
        pose_body_aa: (T, 21, 3) or (T, 63) human body pose [rad].
        fit: the shape fit (skeleton, scale, arms-down rest pose).

    Returns:
        pos: (T, K, 3) [m], relative to keypoint 0 (the same targets as the other retargeters).
        quat: (T, K, 4) wxyz, body orientation targets: human joint orientation · offset, where the offset maps the
            arms-down rest pose onto the body orientations of the robot pose the IK reference finds for it.
    """
    hidx = np.asarray(robot.mapping_human_idx, np.int64)
    pb = np.asarray(pose_body_aa, np.float64).reshape(-1, 21, 3)
    t = pb.shape[0]
    both = np.concatenate((np.asarray(fit.rest_pose_aa, np.float64)[None], pb))  # row 0 = rest pose
    pos = human_keypoints_robot_frame(both, fit.skeleton, hidx, fit.scale)
    _, quat_w = human_fk(np.broadcast_to(ROOT_ORIENT_ROBOT_AA, (t + 1, 3)), both, np.zeros((t + 1, 3)), fit.skeleton)
    q_h = quat_w[:, hidx]  # (T + 1, K, 4)
    # the robot pose of the rest pose: the IK reference on its keypoints (the zero pose differs, e.g. the G1's
    # elbows are bent at zero), so position and orientation targets agree there
    q_rest = solve_ik(TorchFK(robot, torch.float64), pos[:1], weights=np.asarray(robot.mapping_weights),
                      joint_limits=np.asarray(robot.joint_limits), default_pose=robot.default_joint_pos)[0]
    data = mujoco.MjData(robot.model)
    data.qpos[:] = robot.qpos_from(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), q_rest)
    mujoco.mj_kinematics(robot.model, data)
    q_r0 = mat_to_quat(data.xmat[np.asarray(robot.mapping_body_ids, np.int64)].reshape(-1, 3, 3))
    offset = quat_mul(quat_conj(q_h[0]), q_r0)  # (K, 4)
    return pos[1:], quat_mul(q_h[1:], np.broadcast_to(offset, q_h[1:].shape))


def gmr_ik_per_frame(robot: Any, pos_targets: np.ndarray, quat_targets: np.ndarray, *,
                     costs: np.ndarray | None = None, damping: float = 0.5, task_lm_damping: float = 1.0,
                     max_iters: int = 10, tol: float = 1e-3, velocity_limit: float | None = 3.0 * math.pi,
                     solver: str = "daqp", q_init: np.ndarray | None = None,
                     stats: dict[str, Any] | None = None) -> np.ndarray:
    """GMR's per-frame IK (two task tables, position + orientation targets; see the module docstring).

    Args:
        robot: a ``CompiledRobot``.
        pos_targets: (T, K, 3) [m] keypoint positions relative to keypoint 0, robot base frame.
        quat_targets: (T, K, 4) wxyz keypoint-body orientations, robot base frame (:func:`gmr_targets`).
        costs: (2, K, 2) (position, orientation) costs of table 1 and 2 (default :func:`gmr_task_costs`).
        damping: ``solve_ik`` damping (GMR 0.5). task_lm_damping: each task's LM damping (GMR 1).
        max_iters: extra steps per table after the first (GMR 10). tol: continue while the error falls more.
        velocity_limit: joint speed limit [rad/s] in the QP (GMR 3π), or None.
        solver: QP solver (GMR daqp). q_init: (N,) starting joint angles.
        stats: if given, receives ``steps`` (total ``solve_ik`` calls).

    Returns:
        (T, N) joint angles [rad].
    """
    import mink  # noqa: PLC0415 - mink is optional (dev extra): only the baselines need it

    model, names, adr = _keypoint_model(robot)
    c = gmr_task_costs(robot) if costs is None else np.asarray(costs, np.float64)
    cfg = mink.Configuration(model)
    cfg.update(_start_q(model, adr, q_init))
    dt = float(model.opt.timestep)
    limits: list[Any] = [mink.ConfigurationLimit(model)]
    if velocity_limit is not None:
        limits.append(mink.VelocityLimit(model, {d: velocity_limit for d in robot.dof_names}))
    tables: list[list[tuple[int, Any]]] = []
    for tab in range(2):
        tables.append([(k, mink.FrameTask(n, "site", position_cost=float(c[tab, k, 0]),
                                          orientation_cost=float(c[tab, k, 1]), lm_damping=task_lm_damping))
                       for k, n in enumerate(names) if c[tab, k, 0] != 0 or c[tab, k, 1] != 0])
    kp0 = cfg.data.site_xpos[model.site(names[0]).id].copy()
    pos = np.asarray(pos_targets, np.float64)
    quat = np.asarray(quat_targets, np.float64)
    out = np.zeros((pos.shape[0], len(adr)))
    steps = 0

    def error(tasks: Sequence[tuple[int, Any]]) -> float:
        return float(np.linalg.norm(np.concatenate([task.compute_error(cfg) for _, task in tasks])))

    def step(tasks: Sequence[tuple[int, Any]]) -> None:
        vel = mink.solve_ik(cfg, [task for _, task in tasks], dt, solver, damping=damping, limits=limits)
        cfg.integrate_inplace(vel, dt)

    for t in range(pos.shape[0]):
        for tasks in tables:
            for k, task in tasks:
                task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(quat[t, k]), kp0 + pos[t, k]))
            curr = error(tasks)
            step(tasks)
            nxt = error(tasks)
            steps += 1
            n = 0
            while curr - nxt > tol and n < max_iters:
                curr = nxt
                step(tasks)
                nxt = error(tasks)
                steps += 1
                n += 1
        out[t] = cfg.q[adr]
    if stats is not None:
        stats["steps"] = steps
    return out
