"""Differentiable, batched forward kinematics in torch, built from a compiled MuJoCo model.

The body tree, ``body_pos``/``body_quat`` offsets and hinge/slide joint axes and anchors are read once from the
``MjModel``; a forward pass then runs one vectorised step per tree depth level (bodies of one level in one batch), so
its Python overhead is O(depth), not O(bodies). The free joint (if any) on the root body is driven by the optional
``root_pos``/``root_quat`` arguments; without them the root sits at the origin with identity orientation, which is
what the retargeting losses use (root-relative keypoints).

Semantics follow ``mj_kinematics``: a body's frame is its parent's frame composed with ``(body_pos, body_quat)``; each
hinge then rotates the frame about its anchor ``jnt_pos`` and axis ``jnt_axis`` (body frame), each slide translates
it along the axis. A free-joint body's frame is the free joint's pose in the world (its offsets are ignored).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch

from gbc_mj.errors import ConfigError
from gbc_mj.robot.model import CompiledRobot


@dataclass(frozen=True)
class _Level:
    bodies: torch.Tensor  # (L,) body ids at this depth
    parents: torch.Tensor  # (L,) their parent ids
    # joint slots: for slot k, which of this level's bodies have a k-th joint, and its data
    slots: tuple[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], ...]
    # (local rows in level, dof column in joint_pos, axis (S,3), anchor (S,3), is_hinge (S,) bool)


def _quat_to_mat_np(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_to_mat_torch(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) wxyz -> (..., 3, 3), normalising first."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    m = torch.stack((
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ), dim=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def _axis_angle_mat(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues: unit axes (S, 3), angles (B, S) -> (B, S, 3, 3)."""
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack((zero, -z, y, z, zero, -x, -y, x, zero), dim=-1).reshape(axis.shape[:-1] + (3, 3))
    kk = k @ k
    s = torch.sin(angle)[..., None, None]
    c = (1.0 - torch.cos(angle))[..., None, None]
    eye = torch.eye(3, dtype=axis.dtype)
    return eye + s * k + c * kk


def _dof_columns(model: mujoco.MjModel, robot: CompiledRobot | None) -> dict[int, int]:
    """Joint id -> dof column: robot.dof_names order when given, else hinge/slide joints in qpos order."""
    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    joint_cols: dict[int, int] = {}
    if robot is not None:
        for col, name in enumerate(robot.dof_names):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ConfigError(f"TorchFK: dof {name!r} is not a joint of the compiled model")
            joint_cols[jid] = col
        return joint_cols
    order = sorted((int(model.jnt_qposadr[j]), j) for j in range(model.njnt)
                   if int(model.jnt_type[j]) in (hinge, slide))
    return {j: c for c, (_, j) in enumerate(order)}


def _joint_ancestry(model: mujoco.MjModel, joint_cols: dict[int, int], num_dofs: int) -> np.ndarray:
    """Joint ancestry, for the analytic keypoint Jacobian: anc[b, col] = joint col moves body b."""
    anc = np.zeros((model.nbody, num_dofs), dtype=bool)
    for b in range(1, model.nbody):
        anc[b] = anc[model.body_parentid[b]]
        for j in range(int(model.body_jntadr[b]), int(model.body_jntadr[b]) + int(model.body_jntnum[b])):
            if j in joint_cols:
                anc[b, joint_cols[j]] = True
    return anc


class TorchFK:
    """Batched FK of one robot.

    Args:
        robot_or_model: a ``CompiledRobot`` (its ``model``, dof order and mapping table are used) or a bare
            ``mujoco.MjModel`` (dofs = every hinge/slide joint in qpos order; no mapping unless ``keypoint_bodies``).
        dtype: torch dtype of every tensor (float64 for the 1e-5 m agreement check).
        keypoint_bodies: (K,) body ids overriding the mapping table (optional).
        keypoint_offsets: (K, 3) offsets [m] in those bodies' frames (optional).

    Raises:
        ConfigError: the model has a ball joint, or a free joint that is not on a child of the world.
    """

    def __init__(self, robot_or_model: Any, dtype: torch.dtype = torch.float32, *,
                 keypoint_bodies: np.ndarray | None = None, keypoint_offsets: np.ndarray | None = None) -> None:
        if isinstance(robot_or_model, mujoco.MjModel):
            model = robot_or_model
            robot = None
        else:
            robot = robot_or_model
            model = robot.model
        self.dtype = dtype
        self.model_nbody = int(model.nbody)
        self._build(model, robot)
        if keypoint_bodies is None and robot is not None:
            keypoint_bodies = np.asarray(robot.mapping_body_ids, dtype=np.int64)
            keypoint_offsets = np.asarray(robot.mapping_offsets, dtype=np.float64)
        if keypoint_bodies is not None:
            kb = np.asarray(keypoint_bodies, dtype=np.int64)
            ko = np.zeros((len(kb), 3)) if keypoint_offsets is None else np.array(keypoint_offsets, np.float64)
            self.keypoint_bodies = torch.as_tensor(kb.copy())
            self.keypoint_offsets = torch.as_tensor(ko, dtype=dtype)
        else:
            self.keypoint_bodies = None
            self.keypoint_offsets = None

    # ------------------------------------------------------------------ construction
    def _build(self, model: mujoco.MjModel, robot: CompiledRobot) -> None:
        dt = self.dtype
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        joint_cols = _dof_columns(model, robot)
        self.num_dofs = len(joint_cols)
        self.dof_joint_ids = np.array(sorted(joint_cols, key=joint_cols.get), dtype=np.int64)
        self.free_body: int | None = None
        depth = np.zeros(model.nbody, dtype=np.int64)
        for b in range(1, model.nbody):
            depth[b] = depth[model.body_parentid[b]] + 1
        self.depth = depth
        body_pos = torch.as_tensor(np.array(model.body_pos, np.float64), dtype=dt)
        body_rot = torch.as_tensor(np.stack([_quat_to_mat_np(q) for q in model.body_quat]), dtype=dt)
        self._body_pos = body_pos
        self._body_rot = body_rot
        self.joint_body = np.zeros(self.num_dofs, dtype=np.int64)
        self._levels = [self._level(model, np.nonzero(depth == d)[0], joint_cols)
                        for d in range(1, int(depth.max()) + 1 if model.nbody > 1 else 1)]
        self.ancestry = _joint_ancestry(model, joint_cols, self.num_dofs)
        self.joint_axis_local = torch.as_tensor(np.array(model.jnt_axis, np.float64)[self.dof_joint_ids], dtype=dt)
        self.joint_axis_local = self.joint_axis_local / self.joint_axis_local.norm(dim=-1, keepdim=True)
        self.joint_anchor_local = torch.as_tensor(np.array(model.jnt_pos, np.float64)[self.dof_joint_ids],
                                                  dtype=dt)
        self.joint_is_hinge = torch.as_tensor(
            np.asarray(model.jnt_type)[self.dof_joint_ids] == hinge, dtype=torch.bool)

    def _level(self, model: mujoco.MjModel, bodies: np.ndarray, joint_cols: dict[int, int]) -> _Level:
        """The bodies of one tree depth, their parents and joint slots (slot k: the k-th joint of each body);
        records the free root body and each dof's body on the way."""
        dt = self.dtype
        hinge, slide, free = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE), \
            int(mujoco.mjtJoint.mjJNT_FREE)
        slot_lists: list[list[tuple[int, int, np.ndarray, np.ndarray, bool]]] = []
        for row, b in enumerate(bodies):
            adr, num = int(model.body_jntadr[b]), int(model.body_jntnum[b])
            k = 0
            for j in range(adr, adr + num) if num > 0 else ():
                jt = int(model.jnt_type[j])
                if jt == free:
                    if model.body_parentid[b] != 0 or num != 1:
                        raise ConfigError(f"TorchFK: free joint on body {b} is not alone on a child of world")
                    self.free_body = int(b)
                    continue
                if jt not in (hinge, slide):
                    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                    raise ConfigError(f"TorchFK: joint {name!r} is a ball joint; only hinge, slide and a free "
                                      "root are supported")
                if j not in joint_cols:
                    raise ConfigError(f"TorchFK: joint {j} has no dof column")
                while len(slot_lists) <= k:
                    slot_lists.append([])
                slot_lists[k].append((row, joint_cols[j], np.asarray(model.jnt_axis[j], np.float64),
                                      np.asarray(model.jnt_pos[j], np.float64), jt == hinge))
                self.joint_body[joint_cols[j]] = b
                k += 1
        slots = []
        for sl in slot_lists:
            rows = torch.as_tensor([s[0] for s in sl], dtype=torch.long)
            cols = torch.as_tensor([s[1] for s in sl], dtype=torch.long)
            axis = torch.as_tensor(np.stack([s[2] / np.linalg.norm(s[2]) for s in sl]), dtype=dt)
            anchor = torch.as_tensor(np.stack([s[3] for s in sl]), dtype=dt)
            is_h = torch.as_tensor([s[4] for s in sl], dtype=torch.bool)
            slots.append((rows, cols, axis, anchor, is_h))
        return _Level(torch.as_tensor(bodies, dtype=torch.long),
                      torch.as_tensor(model.body_parentid[bodies], dtype=torch.long), tuple(slots))

    # ------------------------------------------------------------------ forward
    def forward(self, joint_pos: torch.Tensor, root_pos: torch.Tensor | None = None,
                root_quat: torch.Tensor | None = None, *, joints_out: dict[int, tuple[torch.Tensor, torch.Tensor]]
                | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Body frames of every body.

        Args:
            joint_pos: (B, N) joint positions [rad or m], the robot's dof order.
            root_pos: (B, 3) free-root position [m], world; None = origin.
            root_quat: (B, 4) free-root orientation wxyz; None = identity.

            joints_out: if given, filled with {dof column: (axis_w (B, 3), anchor_w (B, 3))} (root at the origin
                unless given), the world axis and anchor of every joint at the moment it acts (as ``xaxis`` and
                ``xanchor`` in MuJoCo).

        Returns:
            body_pos (B, nbody, 3) [m] and body_rot (B, nbody, 3, 3), world (body 0 = world).
        """
        q = joint_pos.to(self.dtype)
        bsz = q.shape[0]
        pos: list[torch.Tensor | None] = [None] * self.model_nbody
        rot: list[torch.Tensor | None] = [None] * self.model_nbody
        eye = torch.eye(3, dtype=self.dtype).expand(bsz, 3, 3)
        zero = torch.zeros(bsz, 3, dtype=self.dtype)
        pos[0], rot[0] = zero, eye
        for lev in self._levels:
            par = lev.parents.tolist()
            ppos = torch.stack([pos[p] for p in par], dim=1)  # (B, L, 3)
            prot = torch.stack([rot[p] for p in par], dim=1)  # (B, L, 3, 3)
            bp = self._body_pos[lev.bodies]
            br = self._body_rot[lev.bodies]
            cpos = ppos + (prot @ bp[None, :, :, None])[..., 0]
            crot = prot @ br[None]
            for rows, cols, axis, anchor, is_h in lev.slots:
                r_old = crot[:, rows]
                x_old = cpos[:, rows]
                ang = q[:, cols]
                if joints_out is not None:
                    ax_w = (r_old @ axis[None, :, :, None])[..., 0]
                    an_w = x_old + (r_old @ anchor[None, :, :, None])[..., 0]
                    for i, c in enumerate(cols.tolist()):
                        joints_out[c] = (ax_w[:, i], an_w[:, i])
                if bool(is_h.all()):
                    rj = _axis_angle_mat(axis, ang)
                    r_new = r_old @ rj
                    x_new = x_old + (r_old @ (anchor - (rj @ anchor[None, :, :, None])[..., 0])[..., None])[..., 0]
                else:
                    rj = _axis_angle_mat(axis, torch.where(is_h, ang, torch.zeros_like(ang)))
                    r_new = r_old @ rj
                    lin = torch.where(is_h[None, :, None], torch.zeros_like(x_old),
                                      ang[..., None] * axis[None])
                    off = anchor - (rj @ anchor[None, :, :, None])[..., 0] + lin
                    x_new = x_old + (r_old @ off[..., None])[..., 0]
                crot = crot.index_copy(1, rows, r_new)
                cpos = cpos.index_copy(1, rows, x_new)
            for i, b in enumerate(lev.bodies.tolist()):
                if b == self.free_body:
                    pos[b] = zero if root_pos is None else root_pos.to(self.dtype)
                    rot[b] = eye if root_quat is None else quat_to_mat_torch(root_quat.to(self.dtype))
                else:
                    pos[b] = cpos[:, i]
                    rot[b] = crot[:, i]
        return torch.stack(pos, dim=1), torch.stack(rot, dim=1)

    __call__ = forward

    def keypoints(self, joint_pos: torch.Tensor, root_pos: torch.Tensor | None = None,
                  root_quat: torch.Tensor | None = None) -> torch.Tensor:
        """Mapping-table points (B, K, 3) [m]: body origin + body rotation · offset."""
        if self.keypoint_bodies is None:
            raise ConfigError("TorchFK.keypoints: no mapping table (pass a CompiledRobot or keypoint_bodies)")
        bp, br = self.forward(joint_pos, root_pos, root_quat)
        kb = self.keypoint_bodies
        return bp[:, kb] + (br[:, kb] @ self.keypoint_offsets[None, :, :, None])[..., 0]

    def keypoints_and_jacobian(self, joint_pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keypoints (B, K, 3) with the root at the origin, and their analytic Jacobian (B, K, 3, N).

        Hinge column: axis_w × (p_k − anchor_w); slide column: axis_w; zero where the joint is not an ancestor.
        """
        if self.keypoint_bodies is None:
            raise ConfigError("TorchFK.keypoints_and_jacobian: no mapping table")
        with torch.no_grad():
            joints: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
            bp, br = self.forward(joint_pos, joints_out=joints)
            kb = self.keypoint_bodies
            kp = bp[:, kb] + (br[:, kb] @ self.keypoint_offsets[None, :, :, None])[..., 0]
            axis_w = torch.stack([joints[c][0] for c in range(self.num_dofs)], dim=1)  # (B, N, 3)
            anchor_w = torch.stack([joints[c][1] for c in range(self.num_dofs)], dim=1)
            diff = kp[:, :, None, :] - anchor_w[:, None, :, :]  # (B, K, N, 3)
            col = torch.where(self.joint_is_hinge[None, None, :, None],
                              torch.linalg.cross(axis_w[:, None].expand_as(diff), diff, dim=-1),
                              axis_w[:, None].expand_as(diff))
            mask = torch.as_tensor(self.ancestry[self.keypoint_bodies.numpy()], dtype=self.dtype)  # (K, N)
            jac = (col * mask[None, :, :, None]).permute(0, 1, 3, 2)
        return kp, jac


def robot_fk(robot: CompiledRobot, dtype: torch.dtype = torch.float64) -> TorchFK:
    """The robot's TorchFK in ``dtype``, built once per robot (``robot.derived``)."""
    return robot.derived.get(TorchFK, dtype)
