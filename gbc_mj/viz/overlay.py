"""What a recording shows beside the robot, computed without rerun: the human skeleton over the robot's root
path, and the joint torques of the checked contact forces. Shared by ``gbc-mj convert --rerun`` and
``gbc-mj view``."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gbc_mj.errors import ConfigError, GbcError
from gbc_mj.human.fk import human_fk
from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.transforms import quat_rotate
from gbc_mj.types import ReplayResult, RobotMotion
from gbc_mj.validate.checks import CheckConfig, replay_contact_wrench

_LOG = logging.getLogger(__name__)


def replay_torques(robot: CompiledRobot, replay: ReplayResult, checks: Any = None) -> np.ndarray | None:
    """Joint torques (T, N) [N·m] of the smallest-ratio contact forces
    (:func:`gbc_mj.validate.checks.replay_contact_wrench` with the settings of ``checks``, a
    :class:`gbc_mj.validate.checks.CheckConfig`, default when None): the torques the torque check judges, from
    the replay's own ``qfrc_inverse``; or None if they cannot be had."""
    try:
        cw = replay_contact_wrench(robot, replay, checks or CheckConfig())
    except (GbcError, ValueError) as exc:  # a recording without torque plots is still worth having
        _LOG.warning("torques unavailable: %s", exc)
        return None
    return cw.joint_torque


def human_overlay(robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult) -> np.ndarray:
    """The motion's human pose (``poses``) as (T, 22, 3) joints over the robot: scaled to it, on its root
    path."""
    poses = motion.human_pose_aa
    t = poses.shape[0]
    pos, quat = human_fk(poses[:, :3], poses[:, 3:].reshape(t, 21, 3), np.zeros((t, 3)), builtin_skeleton())
    root = replay.body_pos_w[:, robot.root_body_id]
    yaw = heading_offset(quat[:, 0], replay.body_quat_w[:, robot.root_body_id])
    return align_human_to_robot(pos, root, standing_root_height_m=float(robot.standing_root_height_m),
                                yaw_rad=yaw, per_frame=True)


def align_human_to_robot(human_pos_w: np.ndarray, root_pos_w: np.ndarray, *, scale: float | None = None,
                         standing_root_height_m: float | None = None, yaw_rad: float = 0.0,
                         per_frame: bool = False, offset_w: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Scale the human joints and move them onto (or beside) the robot root trajectory.

    Args:
        human_pos_w: (T, 22, 3) human joint positions, world [m] (SMPL order, index 0 = pelvis).
        root_pos_w: (T, 3) robot root positions [m].
        scale: human -> robot size ratio; None = ``standing_root_height_m`` over the human's median pelvis
            height above its lowest joint (1.0 when neither is given).
        standing_root_height_m: the robot's standing root height [m], used when ``scale`` is None.
        yaw_rad: rotation about world Z [rad] applied after scaling (to face the robot's heading).
        per_frame: pin the pelvis to the root in every frame (d per frame) instead of one median shift; use it
            when the human translation is unknown (a GBC file stores only the robot root).
        offset_w: extra constant shift [m] (e.g. (0, 1, 0) to stand beside the robot instead of over it).

    Returns:
        (T, 22, 3) positions ``Rz(yaw) scale p + d + offset_w``, d = median over frames (or per frame) of
        root - transformed pelvis.
    """
    p = np.asarray(human_pos_w, dtype=np.float64)
    root = np.asarray(root_pos_w, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (22, 3) or root.shape != (p.shape[0], 3):
        raise ConfigError(f"align_human_to_robot: human_pos_w {p.shape} must be (T, 22, 3) and root_pos_w "
                          f"{root.shape} must be (T, 3)")
    if scale is None:
        if standing_root_height_m is None:
            scale = 1.0
        else:
            pelvis_h = np.median(p[:, 0, 2] - p[:, :, 2].min(axis=1))
            scale = float(standing_root_height_m / pelvis_h) if pelvis_h > 1e-3 else 1.0
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    q = scale * p @ rz.T
    d = root - q[:, 0, :]
    if per_frame:
        return q + d[:, None, :] + np.asarray(offset_w, dtype=np.float64)
    return q + np.median(d, axis=0) + np.asarray(offset_w, dtype=np.float64)


def heading_offset(pelvis_quat_w: np.ndarray, root_quat_w: np.ndarray) -> float:
    """Yaw [rad] turning the human's facing direction (SMPL body +Z) onto the robot's (base +X).

    Args:
        pelvis_quat_w: (T, 4) human pelvis orientation (SMPL body frame -> world), wxyz.
        root_quat_w: (T, 4) robot root orientation, wxyz.

    Returns:
        The circular mean over frames of the heading difference, in (-pi, pi].
    """
    fh = quat_rotate(np.asarray(pelvis_quat_w, np.float64), np.array([0.0, 0.0, 1.0]))
    fr = quat_rotate(np.asarray(root_quat_w, np.float64), np.array([1.0, 0.0, 0.0]))
    d = np.arctan2(fr[:, 1], fr[:, 0]) - np.arctan2(fh[:, 1], fh[:, 0])
    return float(np.angle(np.mean(np.exp(1j * d))))
