"""Stage A: fit the human skeleton to the robot (global scale, and betas when a real body model is given).

The human is put in an arms-down rest pose and expressed in the robot base frame (pelvis orientation = R_c, the
SMPL -> robot axes change), both sides are made relative to mapping entry 0 (the root pair), and the scale s (and
betas β) minimise Σ_k w_k ‖s·(J_k(β) − J_0(β)) − (p_k − p_0)‖² over the mapping table, with the robot at its zero
(or default) pose. Posed joint positions are linear in the rest joints, and with a body model the rest joints are
linear in β, so the fit is a (ridge-regularised) linear least-squares problem in (s, s·β): solved exactly, no
iterations (upstream runs Adam for 1000 steps on the same loss, upstream-gbc-facts §13).

Arms-down pose: the SMPL rest pose is a T-pose with the arms along ±x (X = the body's left). A rotation about the
body z (forward) axis at each shoulder joint brings the upper arm to −y (down); the angle is derived from the
skeleton's own shoulder -> elbow direction, which gives upstream's Euler-xyz (0, 0, ∓π/2) for an exact T-pose.

The root-translation scale is the robot's leg length over the human's (hip -> knee -> ankle keypoints), so a small
robot takes proportionally shorter strides and its pelvis moves at a matching height.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gbc_mj.errors import ConfigError
from gbc_mj.human.fk import human_fk
from gbc_mj.human.skeleton import Skeleton
from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.smpl_joints import BODY_JOINT_NAMES, NUM_BODY_JOINTS
from gbc_mj.transforms import QUAT_SMPL_TO_ROBOT, quat_to_mat, quat_to_rotvec, rotvec_to_quat

_LOG = logging.getLogger(__name__)
ROOT_ORIENT_ROBOT_AA = quat_to_rotvec(QUAT_SMPL_TO_ROBOT)  # (3,) SMPL body frame -> robot base axes
_L_SH, _R_SH, _L_EL, _R_EL = (BODY_JOINT_NAMES.index(n) for n in ("L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow"))


@dataclass(frozen=True)
class ShapeFit:
    """Result of :func:`fit_skeleton`.

    Attributes:
        skeleton: the (possibly shape-fitted, unscaled) human skeleton.
        scale: global scale applied to root-relative human joints [-].
        trans_scale: scale applied to the pelvis trajectory [-] (robot / human leg length).
        betas: (S,) fitted shape coefficients, or None without a body model.
        rest_pose_aa: (21, 3) the arms-down rest pose used [rad].
        residual_m: (K,) per-keypoint distance at the fitted scale [m] (rest pose vs robot pose).
    """

    skeleton: Skeleton
    scale: float
    trans_scale: float
    betas: np.ndarray | None
    rest_pose_aa: np.ndarray
    residual_m: np.ndarray


def arms_down_pose(skeleton: Skeleton) -> np.ndarray:
    """(21, 3) body pose [rad] that rotates both upper arms from the skeleton's rest direction to straight down."""
    j = skeleton.rest_joints_smpl
    pose = np.zeros((NUM_BODY_JOINTS - 1, 3))
    for sh, el in ((_L_SH, _L_EL), (_R_SH, _R_EL)):
        v = j[el] - j[sh]
        phi = float(np.arctan2(v[1], v[0]))
        theta = float(np.angle(np.exp(1j * (-0.5 * np.pi - phi))))  # wrap to (-π, π]
        pose[sh - 1] = (0.0, 0.0, theta)
    return pose


def human_keypoints_robot_frame(pose_body_aa: np.ndarray, skeleton: Skeleton, human_idx: np.ndarray,
                                scale: float = 1.0) -> np.ndarray:
    """Root-relative human keypoints in the robot base frame.

    Args:
        pose_body_aa: (T, 21, 3) or (T, 63) body pose [rad].
        skeleton: rest skeleton.
        human_idx: (K,) SMPL joint indices of the mapping table (entry 0 = pelvis side of the root pair).
        scale: multiplies the result.

    Returns:
        (T, K, 3) [m]: scale · R_c · (J_k − J_{idx0}) with the pelvis orientation fixed to R_c.
    """
    pb = np.asarray(pose_body_aa, dtype=np.float64).reshape(-1, NUM_BODY_JOINTS - 1, 3)
    t = pb.shape[0]
    parents = [int(p) for p in skeleton.parents]
    hidx = [int(i) for i in np.asarray(human_idx).reshape(-1)]
    if any(parents[j] >= j for j in range(1, len(parents))):  # not parent-first: the general FK
        ro = np.broadcast_to(ROOT_ORIENT_ROBOT_AA, (t, 3))
        pos, _ = human_fk(ro, pb, np.zeros((t, 3)), skeleton)
        kp = pos[:, hidx]
        return scale * (kp - kp[:, :1])
    # Same FK as human_fk (pelvis at its rest position, orientation R_c), with rotation matrices, and only the
    # mapped joints and their ancestors (one (T, 3, 3) product per joint; no per-level gathers).
    need: set[int] = set()
    for h in hidx:
        j = h
        while j >= 0 and j not in need:
            need.add(j)
            j = parents[j]
    has_child = {parents[j] for j in need if j > 0}
    rest = np.asarray(skeleton.rest_joints_smpl, dtype=np.float64)
    local = quat_to_mat(rotvec_to_quat(pb))  # (T, 21, 3, 3)
    rots = {0: np.broadcast_to(quat_to_mat(rotvec_to_quat(ROOT_ORIENT_ROBOT_AA)), (t, 3, 3))}
    pos_of = {0: np.broadcast_to(rest[0], (t, 3))}
    for j in sorted(need - {0}):
        p = parents[j]
        pos_of[j] = pos_of[p] + rots[p] @ (rest[j] - rest[p])
        if j in has_child:
            rots[j] = rots[p] @ local[:, j - 1]
    kp = np.stack([pos_of[j] for j in hidx], axis=1)
    return scale * (kp - kp[:, :1])


def robot_rest_keypoints(robot: CompiledRobot, fk: TorchFK | None = None, *,
                         use_default_pose: bool = False) -> np.ndarray:
    """(K, 3) root-relative robot mapping keypoints [m] at the zero (or default) joint pose, root at identity."""
    fk = fk or TorchFK(robot, torch.float64)
    q = np.asarray(robot.default_joint_pos, np.float64) if use_default_pose else np.zeros(len(robot.dof_names))
    with torch.no_grad():
        kp = fk.keypoints(torch.as_tensor(q[None], dtype=fk.dtype)).double().numpy()[0]
    return kp - kp[:1]


def _leg_length(points: np.ndarray, human_idx: np.ndarray) -> float | None:
    """Mean hip->knee->ankle length over the legs present in the mapping, or None."""
    idx = list(int(i) for i in human_idx)
    out = []
    for chain in (("L_Hip", "L_Knee", "L_Ankle"), ("R_Hip", "R_Knee", "R_Ankle")):
        js = [BODY_JOINT_NAMES.index(n) for n in chain]
        if all(j in idx for j in js):
            p = [points[idx.index(j)] for j in js]
            out.append(float(np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[1])))
    return float(np.mean(out)) if out else None


_LIMB_JOINTS = frozenset(BODY_JOINT_NAMES.index(n) for n in (
    "L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow"))


def fit_proportions(skeleton: Skeleton, robot_rest_kp: np.ndarray, human_idx: np.ndarray,
                    scale: float) -> Skeleton:
    """Reshape the human rest skeleton so its mapped segments have the robot's proportions (divided by ``scale``).

    A segment runs from a mapped joint to its nearest mapped descendant along the SMPL tree. Segments that hang
    off a limb joint (hip, knee, shoulder, elbow: they rotate in use, and the robot's zero pose may bend them
    differently, e.g. a 90° elbow) get the robot's *length*; the others (pelvis -> hips, pelvis -> chest,
    chest -> shoulders / head, ankle -> toe: fixed structure at rest) get the robot's *vector*. A correction is
    spread over the segment's bones in proportion to their lengths; unmapped branches move with their parents.
    This is the built-in skeleton's counterpart of fitting SMPL betas (which change the same bone offsets).

    Args:
        skeleton: human rest skeleton (SMPL frame).
        robot_rest_kp: (K, 3) robot rest keypoints relative to keypoint 0, robot base frame [m].
        human_idx: (K,) SMPL joint of each keypoint.
        scale: the global human -> robot scale.

    Returns:
        A new :class:`Skeleton` (same floor convention), named ``<name>+fit``.
    """
    rc = quat_to_mat(QUAT_SMPL_TO_ROBOT)  # SMPL -> robot axes
    parents = np.asarray(skeleton.parents)
    off = skeleton.offsets.copy()  # (22, 3) bone vectors, SMPL frame
    hidx = [int(i) for i in human_idx]
    mapped = set(hidx)
    kp_of = {j: robot_rest_kp[hidx.index(j)] for j in mapped}
    assigned = np.zeros(NUM_BODY_JOINTS, dtype=bool)
    depth = np.zeros(NUM_BODY_JOINTS, dtype=np.int64)
    for j in range(1, NUM_BODY_JOINTS):
        depth[j] = depth[parents[j]] + 1
    for k in sorted((j for j in mapped if parents[j] >= 0), key=lambda j: depth[j]):
        chain = [k]
        a = int(parents[k])
        while a >= 0 and a not in mapped:
            chain.append(a)
            a = int(parents[a])
        if a < 0:
            continue
        free = [j for j in chain if not assigned[j]]
        if not free:
            continue
        d_robot = rc.T @ (kp_of[k] - kp_of[a]) / scale  # robot segment in SMPL axes, human size
        d_cur = off[chain].sum(axis=0)
        if a in _LIMB_JOINTS:
            cur = float(np.linalg.norm(d_cur))
            if cur > 1e-9:
                fixed = off[[j for j in chain if assigned[j]]].sum(axis=0) if len(free) < len(chain) else 0.0
                f = (float(np.linalg.norm(d_robot)) - float(np.linalg.norm(fixed))) / \
                    max(float(np.linalg.norm(off[free].sum(axis=0))), 1e-9)
                off[free] *= max(f, 0.05)
        else:
            lens = np.linalg.norm(off[free], axis=1)
            share = lens / lens.sum() if lens.sum() > 1e-9 else np.full(len(free), 1.0 / len(free))
            off[free] += share[:, None] * (d_robot - d_cur)[None]
        assigned[free] = True
    rest = np.zeros_like(off)
    rest[0] = skeleton.rest_joints_smpl[0]
    for j in range(1, NUM_BODY_JOINTS):
        rest[j] = rest[parents[j]] + off[j]
    return Skeleton(rest, skeleton.parents, f"{skeleton.name}+fit", None, skeleton.floor_y)


def fit_skeleton(robot: CompiledRobot, skeleton: Skeleton, *, body_model: Any = None, fk: TorchFK | None = None,
                 use_default_pose: bool = False, beta_ridge: float = 1e-3, proportions: bool = True) -> ShapeFit:
    """Fit the global scale (and betas with a body model) of the human to the robot's rest keypoints.

    Args:
        robot: a ``CompiledRobot`` (mapping table, default pose).
        skeleton: the human rest skeleton (used as is without ``body_model``).
        body_model: optional ``gbc_mj.human.body_model.BodyModel``; its ``skeleton(betas)`` rest joints are
            linear in the betas, which are then fitted too (ridge ``beta_ridge`` on s·β keeps them moderate).
        fk: a TorchFK of ``robot`` to reuse.
        use_default_pose: compare against the robot's default standing pose instead of all-zero joints.
        beta_ridge: ridge weight on s·β [m²].
        proportions: also reshape the mapped segments to the robot's proportions (:func:`fit_proportions`);
            without it a global scale leaves structural errors (e.g. G1's hips are ~2x wider than a human's
            relative to its size) that no joint angles can remove.

    Returns:
        The :class:`ShapeFit`.

    Raises:
        ConfigError: the mapping has fewer than two entries or the fitted scale is not positive.
    """
    hidx = np.asarray(robot.mapping_human_idx, dtype=np.int64)
    if len(hidx) < 2:
        raise ConfigError(f"robot {robot.name}: the mapping table needs at least 2 entries to fit a scale")
    w = np.sqrt(np.asarray(robot.mapping_weights, dtype=np.float64))[:, None]
    target = robot_rest_keypoints(robot, fk, use_default_pose=use_default_pose)
    betas = None
    if body_model is not None:
        nb = int(getattr(body_model, "num_betas", 16))
        nb = min(nb, 16)  # upstream fits the first 16 betas
        sk0 = body_model.skeleton(np.zeros(nb))
        pose = arms_down_pose(sk0)
        a = human_keypoints_robot_frame(pose[None], sk0, hidx)[0]
        cols = []
        for i in range(nb):
            e = np.zeros(nb)
            e[i] = 1.0
            cols.append(human_keypoints_robot_frame(pose[None], body_model.skeleton(e), hidx)[0] - a)
        bmat = np.stack(cols, axis=-1)  # (K, 3, nb): exact (FK is linear in the rest joints)
        design = np.concatenate((a[..., None], bmat), axis=-1) * w[..., None]  # (K, 3, 1+nb)
        design = design.reshape(-1, 1 + nb)
        rhs = (target * w).reshape(-1)
        reg = np.sqrt(beta_ridge) * np.eye(1 + nb)[1:]
        sol, *_ = np.linalg.lstsq(np.concatenate((design, reg)), np.concatenate((rhs, np.zeros(nb))), rcond=None)
        scale = float(sol[0])
        if scale <= 0:
            raise ConfigError(f"robot {robot.name}: the shape fit gave a non-positive scale {scale:.3g}")
        betas = sol[1:] / scale
        skeleton = body_model.skeleton(betas)
    pose = arms_down_pose(skeleton)
    human = human_keypoints_robot_frame(pose[None], skeleton, hidx)[0]
    if betas is None:
        den = float(np.sum((w * human) ** 2))
        scale = float(np.sum((w * human) * (w * target)) / den) if den > 0 else 0.0
        if not scale > 0:
            raise ConfigError(f"robot {robot.name}: the scale fit failed (scale {scale:.3g}); check the mapping")
    leg_h = _leg_length(human, hidx)  # the source body's legs: they made the strides in trans
    if proportions:
        skeleton = fit_proportions(skeleton, target, hidx, scale)
        pose = arms_down_pose(skeleton)
        human = human_keypoints_robot_frame(pose[None], skeleton, hidx)[0]
    residual = np.linalg.norm(scale * human - target, axis=-1)
    leg_r = _leg_length(target, hidx)
    trans_scale = leg_r / leg_h if leg_r and leg_h else scale
    _LOG.debug("shape fit %s: scale %.4f, trans_scale %.4f, mean residual %.3f m", robot.name, scale, trans_scale,
               float(residual[1:].mean()))
    return ShapeFit(skeleton, scale, float(trans_scale), betas, pose, residual)
