"""Left/right mirroring of a robot motion (upstream-gbc-facts §11, Known error E5).

World mirror: the reflection M = diag(1, -1, 1) (the world xz plane; robot base y is left).

- Root: p' = M·p (y -> -y); R' = M·R·M, i.e. the quaternion (w, x, y, z) -> (w, -x, y, -z).
- Joints: q' = sign · q[:, perm] (the robot's MirrorRules, derived from joint names and axes).
- Feet: contact columns permuted by ``foot_perm`` (kinematic and simulator flags alike).
- Human pose (``poses``): local joint rotations mirrored in the SMPL body frame, M_s = diag(-1, 1, 1) (SMPL x is the
  body's left): rotation vector (x, y, z) -> (x, -y, -z), and the left/right body pairs swapped. The root
  orientation (SMPL body -> world) becomes M·R_h·M_s, which as a quaternion is (w, x, y, z) -> (z, y, x, w); this is
  the same mirror as the robot root, because R_robot = R_h·R_cᵀ and R_cᵀ·M·R_c = M_s.

Every step is a sign change or a permutation, so mirror∘mirror is the identity exactly for the robot signals; the
human root goes through rotation vector <-> quaternion conversions (identity to ~1e-15 rad). Derived keys
(velocities, gravity) are not stored in a RobotMotion; the exporter recomputes them from the mirrored primaries.
``keypoint_error_m`` is permuted by ``mirror_rules.keypoint_perm`` when the rules have one, else kept (its
per-clip statistics do not depend on the keypoint order). The title is unchanged; the caller names the file
``<title>_flipped``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gbc_mj.errors import ConfigError
from gbc_mj.smpl_joints import BODY_MIRROR_PAIRS
from gbc_mj.transforms import quat_to_rotvec, rotvec_to_quat
from gbc_mj.types import RobotMotion

_ROOT_QUAT_SIGN = np.array([1.0, -1.0, 1.0, -1.0])  # M·R·M on wxyz
_POS_SIGN = np.array([1.0, -1.0, 1.0])
_SMPL_LOCAL_SIGN = np.array([1.0, -1.0, -1.0])  # M_s·R·M_s on a rotation vector


def _body_perm() -> np.ndarray:
    """Permutation of the 21 body joints (0-based in the 21-joint list) swapping left/right pairs."""
    perm = np.arange(21)
    for a, b in BODY_MIRROR_PAIRS:  # indices in the 22-joint list (0 = pelvis)
        perm[a - 1], perm[b - 1] = b - 1, a - 1
    return perm


BODY_PERM_21 = _body_perm()


def _rules_of(mirror_rules: Any) -> Any:
    rules = getattr(mirror_rules, "mirror", None)
    if rules is not None and hasattr(rules, "perm"):
        return rules  # a CompiledRobot
    return mirror_rules


def check_mirror_rules(perm: np.ndarray, sign: np.ndarray, n: int, what: str = "joint") -> None:
    """Raise ConfigError unless (perm, sign) is an involution on n entries: perm[perm] = id, sign·sign[perm] = 1."""
    perm = np.asarray(perm)
    sign = np.asarray(sign, dtype=np.float64)
    if perm.shape != (n,) or sign.shape != (n,):
        raise ConfigError(f"mirror rules: {what} perm/sign must have {n} entries, got {perm.shape} and {sign.shape}")
    if sorted(perm.tolist()) != list(range(n)):
        raise ConfigError(f"mirror rules: {what} perm is not a permutation of 0..{n - 1}: {perm.tolist()}")
    if not np.array_equal(perm[perm], np.arange(n)):
        raise ConfigError(f"mirror rules: {what} perm is not its own inverse (mirroring twice must be identity)")
    if not np.all(np.abs(sign) == 1.0) or not np.all(sign * sign[perm] == 1.0):
        raise ConfigError(f"mirror rules: {what} signs must be ±1 and equal within each swapped pair")


def mirror_human_pose(pose66: np.ndarray) -> np.ndarray:
    """Mirror a (T, 66) SMPL pose (root rotation vector + 21 local joints), see the module docstring."""
    pose = np.asarray(pose66, dtype=np.float64)
    t = pose.shape[0]
    body = pose[:, 3:].reshape(t, 21, 3)[:, BODY_PERM_21] * _SMPL_LOCAL_SIGN
    q = rotvec_to_quat(pose[:, :3])
    root = quat_to_rotvec(q[:, [3, 2, 1, 0]])
    return np.concatenate((root, body.reshape(t, 63)), axis=1)


def mirror_motion(motion: RobotMotion, mirror_rules: Any) -> RobotMotion:
    """Left/right mirror image of a motion.

    Args:
        motion: the motion to mirror.
        mirror_rules: an object with ``perm`` (N,), ``sign`` (N,) and ``foot_perm`` (F,) (``MirrorRules``), or a
            ``CompiledRobot`` (its ``.mirror`` is used).

    Returns:
        A new :class:`RobotMotion` with ``meta["mirrored"]`` toggled.

    Raises:
        ConfigError: no mirror rules, or rules that are not an involution of the motion's joints/feet.
    """
    rules = _rules_of(mirror_rules)
    if rules is None or not all(hasattr(rules, k) for k in ("perm", "sign", "foot_perm")):
        raise ConfigError(f"cannot mirror {motion.title or 'the motion'}: the robot {motion.robot!r} has no mirror "
                          "rules (need perm, sign and foot_perm; add a [mirror] table to its robot.toml)")
    n = len(motion.dof_names)
    f = len(motion.foot_names)
    perm = np.asarray(rules.perm, dtype=np.int64)
    sign = np.asarray(rules.sign, dtype=np.float64)
    fperm = np.asarray(rules.foot_perm, dtype=np.int64)
    check_mirror_rules(perm, sign, n)
    check_mirror_rules(fperm, np.ones(f), f, what="foot")

    def feet(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None else x[:, fperm]

    kp = motion.keypoint_error_m
    kperm = getattr(rules, "keypoint_perm", None)
    if kp is not None and kperm is not None:
        kp = kp[:, np.asarray(kperm, dtype=np.int64)]
    meta = dict(motion.meta)
    meta["mirrored"] = not bool(meta.get("mirrored", False))
    if not meta["mirrored"]:
        del meta["mirrored"]
    return motion.replace(
        root_pos_w=motion.root_pos_w * _POS_SIGN,
        root_quat_w=motion.root_quat_w * _ROOT_QUAT_SIGN,
        joint_pos=motion.joint_pos[:, perm] * sign,
        joint_pos_raw=motion.joint_pos_raw[:, perm] * sign,
        human_pose_aa=mirror_human_pose(motion.human_pose_aa),
        foot_contact=feet(motion.foot_contact),
        foot_contact_sim=feet(motion.foot_contact_sim),
        keypoint_error_m=kp,
        meta=meta,
    )
