"""Clips built in code on the built-in G1 for the replay / checks / dynamics / validate tests."""

from __future__ import annotations

import numpy as np

from gbc_mj.types import RobotMotion

DT = 0.02


def clean_motion(robot, frames: int = 200, dt: float = DT, title: str = "clean") -> RobotMotion:
    """Standing at the default pose, feet planted, with a gentle upper-body sway (waist yaw, arms, wrists)."""
    t = np.arange(frames) * dt
    names = list(robot.dof_names)
    jp = np.tile(robot.default_joint_pos, (frames, 1))
    for name, amp, hz in (("waist_yaw_joint", 0.15, 0.5), ("left_shoulder_pitch_joint", 0.3, 0.5),
                          ("right_shoulder_pitch_joint", -0.3, 0.5), ("left_wrist_pitch_joint", 0.8, 1.0),
                          ("right_wrist_pitch_joint", -0.8, 1.0)):
        jp[:, names.index(name)] += amp * np.sin(2 * np.pi * hz * t)
    return RobotMotion(robot=robot.name, dof_names=robot.dof_names, dt=dt, joint_pos=jp, joint_pos_raw=jp.copy(),
                       root_pos_w=np.tile(robot.default_qpos[:3], (frames, 1)),
                       root_quat_w=np.tile(robot.default_qpos[3:7], (frames, 1)),
                       human_pose_aa=np.zeros((frames, 66)), foot_names=robot.foot_names, title=title)
