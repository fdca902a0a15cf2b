"""``retarget(robot, motion)``: one human clip -> robot joint angles and root pose (stage 2 of the pipeline).

Joint angles come from the per-robot PoseTransformer (``method="network"``, the checkpoint given or the one shipped
with a built-in robot), polished by one damped Gauss–Newton step on the keypoint error
(:mod:`gbc_mj.retarget.polish`; ``polish_cfg=PolishConfig(steps=0)`` for the bare network), or from the IK reference
(``method="ik"``); ``refine=True`` runs IK warm-started from the network.
The root follows the human pelvis: position = trans_scale · pelvis_w (the shape fit's leg-length ratio, so a small
robot takes proportionally shorter strides) minus the root pair's offset, orientation R_robot = R_pelvis · R_cᵀ
(upstream-gbc-facts §2). ``keypoint_error_m`` is the per-frame, per-keypoint distance between the robot's mapped
points and the scaled human joints, both relative to mapping entry 0 (the root pair), so column 0 is always 0.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gbc_mj import rowops
from gbc_mj.errors import CheckpointError, ConfigError, InvalidMotion
from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.retarget.checkpoint import load_checkpoint
from gbc_mj.retarget.collision import CollisionConfig, avoid_self_collision
from gbc_mj.retarget.fit import ShapeFit, fit_skeleton, human_keypoints_robot_frame
from gbc_mj.retarget.ik import IKConfig, solve_ik
from gbc_mj.retarget.network import PoseTransformer, predict
from gbc_mj.retarget.polish import PolishConfig, polish
from gbc_mj.retarget.torch_fk import robot_fk
from gbc_mj.robot.kinematics import kinematics, root_at_origin_qpos
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.transforms import (
    QUAT_SMPL_TO_ROBOT,
    quat_conj,
    quat_continuity,
    quat_mul,
    quat_rotate,
    rotvec_to_quat,
)
from gbc_mj.types import HumanMotion, RobotMotion

_LOG = logging.getLogger(__name__)
METHODS = ("network", "ik")


# ------------------------------------------------------------------------------- per-robot data (robot.derived)
@dataclass(frozen=True)
class _RestKey:
    """A skeleton as a key of ``robot.derived``: equal when the rest joints are (the fit depends on nothing else)."""

    rest: bytes
    skeleton: Skeleton = field(compare=False, hash=False)


def _fit(robot: CompiledRobot, key: _RestKey) -> ShapeFit:
    return fit_skeleton(robot, key.skeleton, fk=robot_fk(robot))


def shape_fit(robot: CompiledRobot, skeleton: Skeleton) -> ShapeFit:
    """:func:`fit_skeleton` of ``skeleton`` to ``robot``, once per robot and rest pose."""
    rest = np.ascontiguousarray(skeleton.rest_joints_smpl).tobytes()
    return robot.derived.get(_fit, _RestKey(rest, skeleton))


def _network(robot: CompiledRobot, path: str, mtime: float) -> tuple[PoseTransformer, dict[str, Any]]:
    return load_checkpoint(Path(path), robot)


def default_checkpoint(robot: CompiledRobot) -> Path:
    """The checkpoint shipped with a built-in robot (``RobotSpec.checkpoint``), or CheckpointError."""
    ck = getattr(robot.spec, "checkpoint", None)
    if ck is None:
        raise CheckpointError(f"robot {robot.name!r} has no shipped checkpoint; pass --ckpt FILE (train one with "
                              f"`gbc-mj train --robot {robot.name}`) or use --method ik")
    path = Path(ck)
    if not path.is_absolute() and getattr(robot.spec, "config_path", None):
        path = Path(robot.spec.config_path).parent / path
    if not path.is_file():
        raise CheckpointError(f"{path}: the checkpoint of robot {robot.name!r} is missing; pass --ckpt FILE or "
                              "use --method ik")
    return path


def load_network(robot: CompiledRobot, ckpt: Any = None) -> tuple[PoseTransformer, dict[str, Any]]:
    """The network for ``robot``: ``ckpt`` is a file (loaded, cached by path + mtime), None (the shipped one),
    an already loaded ``(net, meta)`` pair from :func:`load_checkpoint`, or a bare PoseTransformer."""
    if isinstance(ckpt, PoseTransformer):
        return ckpt, {}
    if isinstance(ckpt, tuple) and len(ckpt) == 2 and isinstance(ckpt[0], PoseTransformer):
        return ckpt[0], dict(ckpt[1])
    path = Path(ckpt) if ckpt is not None else default_checkpoint(robot)
    try:
        mtime = path.stat().st_mtime
    except OSError:
        raise CheckpointError(f"{path}: checkpoint file not found") from None
    return robot.derived.get(_network, str(path.resolve()), mtime)  # a rewritten file is read again


# ------------------------------------------------------------------------------------------------- helpers
def human_targets(robot: CompiledRobot, motion: HumanMotion, fit: ShapeFit) -> np.ndarray:
    """(T, K, 3) scaled root-relative human keypoints in the robot base frame [m]."""
    return human_keypoints_robot_frame(motion.pose_body_aa, fit.skeleton, np.asarray(robot.mapping_human_idx),
                                       fit.scale)


def robot_keypoints_rel(robot: CompiledRobot, joint_pos: np.ndarray, *, batch: int = 8192,
                        frames: Any = None) -> np.ndarray:
    """(T, K, 3) robot mapping keypoints relative to keypoint 0, root at identity [m].

    Evaluated with MuJoCo's own ``mj_kinematics`` (float64; a few µs a frame, several times cheaper than the
    torch FK for plain evaluation), so the reported error is measured on the compiled model itself.
    ``frames``: that kinematics (``gbc_mj.robot.kinematics.KinematicFrames`` of ``joint_pos``, root at the
    origin) when the caller has it already.
    """
    del batch  # kept for callers; MuJoCo needs no batching
    fr = frames if frames is not None else kinematics(robot.model, root_at_origin_qpos(robot, joint_pos))
    bodies = np.asarray(robot.mapping_body_ids)
    offsets = np.asarray(robot.mapping_offsets, dtype=np.float64)
    kp = fr.body_pos_w[:, bodies] + np.einsum("tkij,kj->tki", fr.body_mat_w[:, bodies], offsets)
    return kp - kp[:, :1]


def keypoint_errors(robot: CompiledRobot, joint_pos: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(T, K) distances [m] between robot keypoints and targets, both root-relative."""
    return rowops.norm(robot_keypoints_rel(robot, joint_pos) - targets)


def keypoint_errors_of(robot: CompiledRobot, human: HumanMotion, joint_pos: np.ndarray, *,
                       skeleton: Skeleton | None = None, replay: Any = None) -> np.ndarray:
    """(T, K) keypoint errors [m] of any joint trajectory of ``human``'s frames (e.g. after post-processing and
    the contact fix), against the same scaled human targets :func:`retarget` used (the shape fit of the clip's
    own skeleton, or ``skeleton``, the built-in one when None).

    ``replay``: a :class:`gbc_mj.types.ReplayResult` of those joints; its body poses give the robot keypoints
    (root-relative, in the root frame) without another ``mj_kinematics`` pass.
    """
    sk = Skeleton.from_motion(human, skeleton or builtin_skeleton())
    targets = human_targets(robot, human, shape_fit(robot, sk))
    if replay is None:
        return keypoint_errors(robot, np.asarray(joint_pos, dtype=np.float64), targets)
    bodies = np.asarray(robot.mapping_body_ids)
    offsets = np.asarray(robot.mapping_offsets, dtype=np.float64)
    q = np.asarray(replay.body_quat_w[:, bodies], dtype=np.float64)  # (T, K, 4)
    kp = replay.body_pos_w[:, bodies] + quat_rotate(q, np.broadcast_to(offsets, q.shape[:-1] + (3,)))
    q_root = np.asarray(replay.body_quat_w[:, int(robot.root_body_id)], dtype=np.float64)[:, None]
    rel = quat_rotate(quat_conj(q_root), kp - kp[:, :1])  # world -> root frame
    return rowops.norm(rel - targets)


def keypoint_error_stats(err: np.ndarray, *, skip_root: bool = True) -> dict[str, float]:
    """{mean, median, p95, max} of keypoint errors [cm] over frames and keypoints.

    Args:
        err: (T, K) errors [m] (``RobotMotion.keypoint_error_m``).
        skip_root: drop column 0 (the root pair, 0 by construction) so it does not dilute the statistics.
    """
    e = np.asarray(err, dtype=np.float64)
    if skip_root and e.ndim == 2 and e.shape[1] > 1:
        e = e[:, 1:]
    e = e[np.isfinite(e)] * 100.0
    if e.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"mean": float(e.mean()), "median": float(np.median(e)), "p95": float(np.percentile(e, 95)),
            "max": float(e.max())}


def root_pose(robot: CompiledRobot, motion: HumanMotion, fit: ShapeFit) -> tuple[np.ndarray, np.ndarray]:
    """Robot root position (T, 3) [m] and orientation (T, 4) wxyz from the human pelvis."""
    q_h = rotvec_to_quat(motion.root_orient_aa)
    q_r = quat_continuity(quat_mul(q_h, quat_conj(QUAT_SMPL_TO_ROBOT)[None]))
    q_r = q_r / rowops.norm(q_r, keepdims=True)
    pelvis_w = fit.skeleton.rest_joints_smpl[0][None] + np.asarray(motion.trans_w)
    off0 = np.asarray(robot.mapping_offsets[0], dtype=np.float64)
    # The leg-length ratio, horizontally and vertically: the legs follow the human's joint angles on the robot's
    # own leg lengths, so a human foot that stands still stays (nearly) still on the robot (measured on real
    # walks: the keypoint scale instead doubled the planted feet's travel). Vertically the two scales differ by
    # a near-constant (scale - trans_scale) x pelvis height, which the contact fix's ground alignment removes.
    pos = fit.trans_scale * pelvis_w - quat_rotate(q_r, np.broadcast_to(off0, pelvis_w.shape))
    return pos, q_r


# --------------------------------------------------------------------------------------------------- main
def retarget(robot: CompiledRobot, motion: HumanMotion, method: str = "network", ckpt: Any = None,
             refine: bool = False, *, skeleton: Skeleton | None = None, ik_cfg: IKConfig = IKConfig(),
             body_model: Any = None, polish_cfg: PolishConfig = PolishConfig(),
             collision_cfg: CollisionConfig = CollisionConfig()) -> RobotMotion:
    """Retarget one clip.

    Args:
        robot: the ``CompiledRobot``.
        motion: the human clip (resampled).
        method: "network" (PoseTransformer) or "ik" (the IK reference).
        ckpt: checkpoint file for "network"; None = the robot's shipped checkpoint; or a loaded
            ``(net, meta)`` pair / PoseTransformer (see :func:`load_network`).
        refine: after the network, run the IK warm-started from its output.
        skeleton: rest skeleton when the clip carries none (built-in 1.70 m when None).
        ik_cfg: IK settings.
        body_model: a ``gbc_mj.human.body_model.BodyModel``: its betas are fitted to the robot too (the network
            was trained on its own fitted skeleton and is used unchanged).
        polish_cfg: Gauss–Newton polish of the network's output (``steps=0``: the bare network).
        collision_cfg: self-collision avoidance after the polish / IK (:mod:`gbc_mj.retarget.collision`;
            ``enabled=False``: off). Its statistics go to ``meta["self_collision"]``.

    Returns:
        A :class:`RobotMotion` (joint_pos clamped to the limits, joint_pos_raw before the clamp, keypoint errors).

    Raises:
        ConfigError: unknown method. CheckpointError: bad or foreign checkpoint. InvalidMotion: no frames.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown retarget method {method!r}; valid: {', '.join(METHODS)}")
    if motion.num_frames < 2:
        raise InvalidMotion(f"{motion.source_path or '<motion>'}: no usable frames to retarget")
    t0 = time.perf_counter()
    sk = Skeleton.from_motion(motion, skeleton or builtin_skeleton())
    fit = shape_fit(robot, sk) if body_model is None else fit_skeleton(robot, sk, body_model=body_model,
                                                                          fk=robot_fk(robot))
    targets = human_targets(robot, motion, fit)
    lim = np.asarray(robot.joint_limits, dtype=np.float64)
    meta: dict[str, Any] = {"retarget_method": method, "scale": fit.scale, "trans_scale": fit.trans_scale,
                            "skeleton": sk.name}
    if motion.source_skeleton is not None:  # what the loader detected (BVH joints, axes, unit, floor)
        meta["source_skeleton"] = motion.source_skeleton.as_dict()
    q_init = None
    if method == "network":
        net, nmeta = load_network(robot, ckpt)
        raw = predict(net, motion.pose_body_aa.reshape(motion.num_frames, 63))
        meta["checkpoint"] = str(ckpt) if isinstance(ckpt, (str, Path)) else \
            (str(default_checkpoint(robot)) if ckpt is None else "<in-memory>")
        meta["checkpoint_robot"] = nmeta.get("robot")
        meta["polish_steps"] = int(polish_cfg.steps)
        if polish_cfg.steps > 0:
            raw = polish(robot, raw, targets, polish_cfg)
        q_init = raw
    if method == "ik" or refine:
        raw = solve_ik(robot_fk(robot), targets, weights=np.asarray(robot.mapping_weights), joint_limits=lim,
                       velocity_limits=np.asarray(robot.velocity_limits), dt=motion.dt, q_init=q_init,
                       default_pose=np.asarray(robot.default_joint_pos), cfg=ik_cfg)
        if refine and method == "network":
            meta["retarget_method"] = "network+ik"
    joint_pos = np.clip(raw, lim[:, 0], lim[:, 1])
    frames = kinematics(robot.model, root_at_origin_qpos(robot, joint_pos))  # shared by both steps below
    changed = None
    if collision_cfg.enabled:
        col = avoid_self_collision(robot, joint_pos, motion.dt, collision_cfg, frames=frames)
        changed = col.changed
        raw = raw + (col.joint_pos - joint_pos)  # the correction applies to the pre-clamp output too
        joint_pos = col.joint_pos
        meta["self_collision"] = col.stats.as_dict()
    err = rowops.norm(robot_keypoints_rel(robot, joint_pos, frames=frames) - targets)
    if changed is not None and changed.any():
        err[changed] = keypoint_errors(robot, joint_pos[changed], targets[changed])
    root_pos, root_quat = root_pose(robot, motion, fit)
    seconds = time.perf_counter() - t0
    meta["retarget_seconds"] = seconds
    title = Path(motion.source_path).stem if motion.source_path else ""
    return RobotMotion(
        robot=robot.name, dof_names=tuple(robot.dof_names), dt=motion.dt, joint_pos=joint_pos,
        joint_pos_raw=raw, root_pos_w=root_pos, root_quat_w=root_quat, human_pose_aa=motion.poses66,
        foot_names=tuple(robot.foot_names), title=title, source_fps=motion.source_fps, keypoint_error_m=err,
        meta=meta)
