"""Vectorised forward kinematics of the SMPL-topology skeleton.

SMPL semantics: the pelvis is at ``rest_pelvis + trans`` (``trans`` is *not* rotated), every joint rotates its
children about its own rest position, and ``root_orient`` maps the SMPL body frame to the world. Global joint
orientations are the products of the local rotations down the tree (rest frame = SMPL body frame).
"""

from __future__ import annotations

import functools

import numpy as np

from gbc_mj.errors import InvalidMotion
from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.smpl_joints import HAND_PARENTS, NUM_BODY_JOINTS, NUM_HAND_JOINTS
from gbc_mj.transforms import quat_mul, quat_rotate, rotvec_to_quat


def _check(name: str, a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape:
        raise InvalidMotion(f"human_fk: {name} has shape {a.shape}, expected {shape}")
    return a


def human_fk(root_orient_aa: np.ndarray, pose_body_aa: np.ndarray, trans_w: np.ndarray,
             skeleton: Skeleton | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions and orientations for every frame.

    Args:
        root_orient_aa: (T, 3) pelvis orientation, axis-angle [rad] (SMPL body frame -> world).
        pose_body_aa: (T, 21, 3) local rotations of joints 1..21, axis-angle [rad]; (T, 63) is accepted.
        trans_w: (T, 3) SMPL translation [m].
        skeleton: rest skeleton (built-in 1.70 m when None).

    Returns:
        pos_w: (T, 22, 3) joint positions [m], world.
        quat_w: (T, 22, 4) joint orientations, rest (SMPL body) frame -> world, wxyz.

    Raises:
        InvalidMotion: on shape mismatches.
    """
    sk = skeleton if skeleton is not None else builtin_skeleton()
    ro = np.asarray(root_orient_aa, dtype=np.float64)
    t = ro.shape[0] if ro.ndim == 2 else -1
    _check("root_orient_aa", ro, (t, 3))
    pb = np.asarray(pose_body_aa, dtype=np.float64)
    if pb.shape == (t, 63):
        pb = pb.reshape(t, 21, 3)
    _check("pose_body_aa", pb, (t, 21, 3))
    tr = _check("trans_w", trans_w, (t, 3))
    local = rotvec_to_quat(np.concatenate((ro[:, None, :], pb), axis=1))  # (T, 22, 4)
    return _chain(local, sk.rest_joints_smpl, sk.parents, sk.rest_joints_smpl[0] + tr)


def _chain(local_q: np.ndarray, rest: np.ndarray, parents: tuple[int, ...] | np.ndarray,
           root_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Propagate local rotations (T, J, 4) down a tree whose parents precede their children.

    Joints are processed one tree depth at a time (all joints of a depth in one vectorised step), so the cost is
    a handful of numpy calls per level rather than per joint.
    """
    t, n = local_q.shape[:2]
    parents = np.asarray(parents, dtype=np.int64)
    rest = np.asarray(rest, dtype=np.float64)
    pos = np.empty((t, n, 3))
    quat = np.empty((t, n, 4))
    pos[:, 0] = root_pos
    quat[:, 0] = local_q[:, 0]
    for level in _levels(tuple(int(p) for p in parents)):
        par = parents[level]
        qp = quat[:, par]
        quat[:, level] = quat_mul(qp, local_q[:, level])
        pos[:, level] = pos[:, par] + quat_rotate(qp, rest[level] - rest[par])
    return pos, quat


@functools.lru_cache(maxsize=16)
def _levels(parents: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """Joint indices grouped by depth below the root (root excluded), shallow first."""
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return tuple(np.array([j for j in range(1, len(parents)) if depth[j] == d], dtype=np.int64)
                 for d in range(1, max(depth) + 1))


def human_fk_hands(root_orient_aa: np.ndarray, pose_body_aa: np.ndarray, trans_w: np.ndarray,
                   pose_hand_aa: np.ndarray | None, skeleton: Skeleton | None = None,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`human_fk` but with the 30 hand joints appended: (T, 52, 3) and (T, 52, 4).

    ``pose_hand_aa`` (T, 30, 3) may be None (flat hands). The skeleton must carry ``hand_rest``.
    """
    sk = skeleton if skeleton is not None else builtin_skeleton()
    if sk.hand_rest is None:
        raise InvalidMotion(f"human_fk_hands: skeleton {sk.name} has no hand joints")
    pos, quat = human_fk(root_orient_aa, pose_body_aa, trans_w, sk)
    t = pos.shape[0]
    hand = np.zeros((t, NUM_HAND_JOINTS, 3)) if pose_hand_aa is None else \
        _check("pose_hand_aa", pose_hand_aa, (t, NUM_HAND_JOINTS, 3))
    rest = np.concatenate((sk.rest_joints_smpl, sk.hand_rest), axis=0)
    out_p = np.concatenate((pos, np.empty((t, NUM_HAND_JOINTS, 3))), axis=1)
    out_q = np.concatenate((quat, np.empty((t, NUM_HAND_JOINTS, 4))), axis=1)
    hq = rotvec_to_quat(hand)
    for i, p in enumerate(HAND_PARENTS):
        j = NUM_BODY_JOINTS + i
        out_q[:, j] = quat_mul(out_q[:, p], hq[:, i])
        out_p[:, j] = out_p[:, p] + quat_rotate(out_q[:, p], rest[j] - rest[p])
    return out_p, out_q


def motion_fk(motion: object, skeleton: Skeleton | None = None) -> tuple[np.ndarray, np.ndarray]:
    """FK of a :class:`gbc_mj.types.HumanMotion`.

    Uses the clip's own ``rest_joints_smpl`` when it has one (BVH input), else ``skeleton`` (built-in when None).

    Returns:
        pos_w (T, 22, 3) [m] and quat_w (T, 22, 4), as :func:`human_fk`.
    """
    sk = Skeleton.from_motion(motion, skeleton)
    return human_fk(motion.root_orient_aa, motion.pose_body_aa, motion.trans_w, sk)  # type: ignore[attr-defined]
