"""Small RobotMotion builders shared by the post-processing tests (not a test module)."""

from __future__ import annotations

import numpy as np

from gbc_mj.transforms import quat_from_yaw, quat_mul, rotvec_to_quat
from gbc_mj.types import RobotMotion


def walking_motion(t: int = 200, n: int = 6, dt: float = 0.02, *, seed: int = 0, period_s: float = 1.0,
                   feet: int = 2) -> RobotMotion:
    """A periodic gait-like motion: sinusoidal joints, forward root with a heading turn and a small tilt."""
    rng = np.random.default_rng(seed)
    time = np.arange(t) * dt
    phase = 2 * np.pi * time / period_s
    q = 0.4 * np.sin(phase[:, None] + np.linspace(0, np.pi, n)[None])
    yaw = 0.7 + 0.2 * time
    tilt = rotvec_to_quat(np.stack((0.05 * np.sin(phase), 0.1 + 0 * time, 0 * time), axis=1))
    quat = quat_mul(quat_from_yaw(yaw), tilt)
    pos = np.stack((1.0 + 0.8 * time, -0.5 + 0.1 * time, 0.75 + 0.01 * np.sin(2 * phase)), axis=1)
    human = rng.normal(scale=0.3, size=(t, 66))
    fc = np.stack([np.sin(phase + k * np.pi) > 0 for k in range(feet)], axis=1)
    return RobotMotion(robot="toy", dof_names=tuple(f"j{i}" for i in range(n)), dt=dt, joint_pos=q,
                       joint_pos_raw=q + rng.normal(scale=0.01, size=q.shape), root_pos_w=pos, root_quat_w=quat,
                       human_pose_aa=human, foot_names=tuple(f"foot{k}" for k in range(feet)), foot_contact=fc,
                       foot_contact_sim=~fc, title="walk_poses", fpath="DS/subj", source_fps=120.0,
                       keypoint_error_m=np.abs(rng.normal(scale=0.02, size=(t, 4))))
