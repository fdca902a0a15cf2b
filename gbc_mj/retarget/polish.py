"""Gauss–Newton polish of network joint angles: one damped least-squares step on the keypoint error, in bulk.

The PoseTransformer lands close to the IK optimum but not on it (its error is 1.5-1.7× the IK reference's on
held-out clips, mostly in the arms). From that close a start, the keypoint error is nearly linear in the joint
angles, so a single Gauss–Newton step removes most of the rest: measured on the G1 benchmark frames it takes the
shipped network from 1.67× to 1.10× the IK reference's mean error, for about as much time again as the network
itself (one core: 65.8 k frames/s alone, 35.1 k with the step; validation/reports/bench_retarget.md).

Per step, for every frame at once:

- the robot's body frames and joint axes from MuJoCo's own ``mj_kinematics`` (:mod:`gbc_mj.robot.kinematics`), so
  the step is taken on the compiled model the error is measured on;
- the root-relative residual r = (p_k − p_0) − target_k of every mapping keypoint k [m];
- the analytic Jacobian, only for the (keypoint, dof) pairs where the dof moves the keypoint: a hinge's column is
  axis_w × (p_k − anchor_w), a slide's is axis_w;
- the damped normal equations (JᵀWJ + λI) Δq = −JᵀWr, split into the independent blocks of dofs that share no
  keypoint (for a humanoid: each leg, and the waist with both arms), each solved by a Cholesky factorisation
  vectorised over frames (LAPACK's batched small solves pay a per-matrix overhead larger than the maths);
- the step is projected into the joint limits, so the output stays inside them like the network's.

No joint-velocity limit is imposed (the network has none either; the post-processing filters and the feasibility
checks see the result). Weights W are the mapping table's, as in the IK reference and the training loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch
from scipy.sparse.csgraph import connected_components

from gbc_mj.errors import ConfigError
from gbc_mj.retarget.torch_fk import robot_fk
from gbc_mj.robot.kinematics import kinematics, root_at_origin_qpos
from gbc_mj.robot.model import CompiledRobot


@dataclass(frozen=True)
class PolishConfig:
    """Settings of :func:`polish`.

    Attributes:
        steps: Gauss–Newton steps (0 = off). One takes most of the gain; each costs about the same.
        damping: λ added to JᵀWJ [m²]; 1e-3 measured best of 3e-4 .. 3e-3 on the G1 benchmark frames.
        batch_frames: frames solved together.
    """

    steps: int = 1
    damping: float = 1e-3
    batch_frames: int = 1024  # frames per batch: ~15 KB a frame stays in the CPU caches (G1, one core: 10-14
    # µs/frame at 1024 against 19-21 at 2048-8192)

    def __post_init__(self) -> None:
        if int(self.steps) < 0:
            raise ConfigError(f"PolishConfig.steps must be >= 0, got {self.steps}")
        if not self.damping > 0:
            raise ConfigError(f"PolishConfig.damping must be > 0 [m^2], got {self.damping}")
        if int(self.batch_frames) < 1:
            raise ConfigError(f"PolishConfig.batch_frames must be >= 1, got {self.batch_frames}")


@dataclass(frozen=True)
class _Block:
    """One independent block of dofs, whose weighted Jacobian and residual are laid out as a dense
    (3m, n + 1) matrix [J | r] in the step's flat buffer."""

    dofs_np: np.ndarray  # (n,) dof columns
    keypoints: np.ndarray  # (m,) keypoints the block's dofs move
    start: int  # offset of the block's (3m, n + 1) [J | r] matrix in the step's flat buffer
    damping_eye: torch.Tensor  # (n, n) identity (float32)


@dataclass(frozen=True)
class _Plan:
    """Per-robot constants of the polish (built once, cached by model hash)."""

    bodies: torch.Tensor  # (K,) mapping bodies
    offset_kp: torch.Tensor  # (J,) keypoints with a nonzero offset from their body's origin
    offset_bodies: torch.Tensor  # (J,) their bodies
    offset_vecs: torch.Tensor  # (J, 3) their offsets [m], body frame
    sqrt_w: torch.Tensor  # (K,) square roots of the keypoint weights
    pair_sqrt_w: torch.Tensor  # (P,) the same per pair
    pair_kp: torch.Tensor  # (P,) keypoint of each pair
    pair_jnt: torch.Tensor  # (P,) MuJoCo joint id of each pair's dof
    pair_own: torch.Tensor  # (P,) 1 where the dof moves keypoint k itself
    pair_root: torch.Tensor  # (P,) 1 where it moves keypoint 0 (subtracted: the residual is root-relative)
    pair_hinge: torch.Tensor  # (P,) bool
    root_moves: bool  # some dof moves keypoint 0
    all_hinge: bool
    blocks: tuple[_Block, ...]
    aug_size: int  # length of the flat buffer of all blocks' [J | r]
    aug_jac_index: torch.Tensor  # (P * 3,) destination of each pair's Jacobian column entries
    aug_res_src: torch.Tensor  # (R,) residual entries (flat (K, 3)) the blocks use
    aug_res_index: torch.Tensor  # (R,) their destinations


def _dof_blocks(moves: np.ndarray) -> np.ndarray:
    """(N,) block index of each dof (-1: it moves no keypoint) from ``moves`` (K, N): dofs are in one block when
    a chain of shared keypoints links them, so the normal equations are block-diagonal over these blocks."""
    m = moves.astype(np.int64)
    _, labels = connected_components((m.T @ m) > 0, directed=False)
    used = moves.any(axis=0)
    out = -np.ones(moves.shape[1], dtype=np.int64)
    _, out[used] = np.unique(labels[used], return_inverse=True)
    return out


def _plan(robot: CompiledRobot) -> _Plan:
    """The robot's :class:`_Plan`, built once (``robot.derived``)."""
    return robot.derived.get(_build_plan)


def _build_plan(robot: CompiledRobot) -> _Plan:
    model = robot.model
    fk = robot_fk(robot)
    kb = np.array(robot.mapping_body_ids, dtype=np.int64)  # a writable copy (torch views it)
    anc = np.asarray(fk.ancestry, dtype=bool)[kb]  # (K, N)
    eff = anc | anc[:1]  # dofs that move p_k - p_0
    pk, pc = np.nonzero(eff)
    jid = np.asarray(fk.dof_joint_ids)[pc]
    hinge = np.asarray(model.jnt_type)[jid] == int(mujoco.mjtJoint.mjJNT_HINGE)
    comp = _dof_blocks(eff)
    nblocks = int(comp.max()) + 1 if comp.size else 0
    blocks = []
    jac_index = np.zeros((len(pk), 3), dtype=np.int64)  # where each pair's column (x, y, z) goes
    res_index: list[np.ndarray] = []  # where each block's residual rows come from (into the flat (K, 3))
    res_dest: list[np.ndarray] = []
    start = 0
    for b in range(nblocks):
        dofs = np.flatnonzero(comp == b)
        sel = np.flatnonzero(np.isin(pc, dofs))
        kps = np.unique(pk[sel])
        m, nb = len(kps), len(dofs)
        lk = np.searchsorted(kps, pk[sel])
        ld = np.searchsorted(dofs, pc[sel])
        rows = lk[:, None] * 3 + np.arange(3)[None]  # (p, 3) rows of [J | r]
        jac_index[sel] = start + rows * (nb + 1) + ld[:, None]
        res_dest.append(start + (np.arange(m * 3)) * (nb + 1) + nb)
        res_index.append((kps[:, None] * 3 + np.arange(3)[None]).ravel())
        blocks.append(_Block(dofs, kps, start, torch.eye(nb, dtype=_DT)))
        start += m * 3 * (nb + 1)
    # the residual is (K, 3) flat; a keypoint no block needs is not copied
    res_src = np.concatenate(res_index) if res_index else np.zeros(0, np.int64)
    res_dst = np.concatenate(res_dest) if res_dest else np.zeros(0, np.int64)
    sw = np.sqrt(np.asarray(robot.mapping_weights, np.float64))
    offsets = np.array(robot.mapping_offsets, dtype=np.float64)
    off_kp = np.flatnonzero(np.any(offsets != 0, axis=1))
    plan = _Plan(
        bodies=torch.as_tensor(kb), offset_kp=torch.as_tensor(off_kp), offset_bodies=torch.as_tensor(kb[off_kp]),
        offset_vecs=torch.as_tensor(offsets[off_kp], dtype=_DT),
        sqrt_w=torch.as_tensor(sw, dtype=_DT), pair_sqrt_w=torch.as_tensor(sw[pk], dtype=_DT),
        pair_kp=torch.as_tensor(pk), pair_jnt=torch.as_tensor(jid),
        pair_own=torch.as_tensor(anc[pk, pc], dtype=_DT), pair_root=torch.as_tensor(anc[0, pc], dtype=_DT),
        pair_hinge=torch.as_tensor(hinge), root_moves=bool(anc[0].any()), all_hinge=bool(hinge.all()),
        blocks=tuple(blocks), aug_size=start, aug_jac_index=torch.as_tensor(jac_index.ravel()),
        aug_res_src=torch.as_tensor(res_src), aug_res_index=torch.as_tensor(res_dst))
    return plan


def cholesky_solve(h: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """x with h x = g for symmetric positive-definite h (n, n, B) and g (n, B), batch LAST.

    One column at a time over the whole batch: with the batch as the contiguous axis every operation is a plain
    vector operation over frames, faster than LAPACK's per-matrix calls for the small n of a dof block.
    """
    n = h.shape[0]
    low = torch.zeros_like(h)
    for j in range(n):
        row = low[j, :j]  # (j, B)
        d = torch.sqrt(h[j, j] - (row * row).sum(0))
        low[j, j] = d
        if j + 1 < n:
            low[j + 1:, j] = (h[j + 1:, j] - (low[j + 1:, :j] * row[None]).sum(1)) / d
    y = torch.empty_like(g)
    for j in range(n):
        y[j] = (g[j] - (low[j, :j] * y[:j]).sum(0)) / low[j, j]
    x = torch.empty_like(g)
    for j in range(n - 1, -1, -1):
        x[j] = (y[j] - (low[j + 1:, j] * x[j + 1:]).sum(0)) / low[j, j]
    return x


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a × b over the last axis (3), written out: several times faster than ``torch.linalg.cross`` here."""
    a0, a1, a2 = a.unbind(-1)
    b0, b1, b2 = b.unbind(-1)
    return torch.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), dim=-1)


_DT = torch.float32  # the step's arithmetic: the correction is ~1 cm, float32 round-off is ~1e-7 of it


def _step(robot: CompiledRobot, plan: _Plan, q: np.ndarray, target: torch.Tensor, *, lo: np.ndarray,
          hi: np.ndarray, damping: float) -> np.ndarray:
    t = q.shape[0]
    fr = kinematics(robot.model, root_at_origin_qpos(robot, q))
    kp = torch.from_numpy(fr.body_pos_w).index_select(1, plan.bodies).to(_DT)  # (T, K, 3)
    if len(plan.offset_kp):  # keypoints off their body's origin: + R_body · offset
        xmat = torch.from_numpy(fr.body_mat_w).index_select(1, plan.offset_bodies).to(_DT)
        kp[:, plan.offset_kp] += (xmat * plan.offset_vecs[None, :, None, :]).sum(-1)
    res = ((kp - kp[:, :1]) - target) * plan.sqrt_w[None, :, None]
    axis = torch.from_numpy(fr.joint_axis_w).to(_DT).index_select(1, plan.pair_jnt)  # (T, P, 3)
    anchor = torch.from_numpy(fr.joint_anchor_w).to(_DT).index_select(1, plan.pair_jnt)
    if plan.root_moves:
        own, root = plan.pair_own[None, :, None], plan.pair_root[None, :, None]
        lever = own * kp.index_select(1, plan.pair_kp) - root * kp[:, :1] - (own - root) * anchor
    else:
        lever = kp.index_select(1, plan.pair_kp) - anchor
    col = _cross(axis, lever)
    if not plan.all_hinge:
        slide = axis * (plan.pair_own - plan.pair_root)[None, :, None]
        col = torch.where(plan.pair_hinge[None, :, None], col, slide)
    col = col * plan.pair_sqrt_w[None, :, None]
    # every block's weighted Jacobian, with the residual appended as its last column: [J | r]ᵀ[J | r] gives
    # JᵀJ and Jᵀr in one batched product
    aug = torch.zeros(t, plan.aug_size, dtype=_DT)
    aug.index_copy_(1, plan.aug_jac_index, col.reshape(t, -1))
    aug.index_copy_(1, plan.aug_res_index, res.reshape(t, -1).index_select(1, plan.aug_res_src))
    dq = np.zeros_like(q)
    for blk in plan.blocks:
        m, n = len(blk.keypoints), len(blk.dofs_np)
        a = aug[:, blk.start:blk.start + m * 3 * (n + 1)].view(t, m * 3, n + 1)
        prod = torch.bmm(a.transpose(1, 2), a)  # (T, n+1, n+1)
        h = prod[:, :n, :n].permute(1, 2, 0) + blk.damping_eye[..., None] * damping  # (n, n, T)
        x = cholesky_solve(h.contiguous(), -prod[:, :n, n].T.contiguous())
        dq[:, blk.dofs_np] = x.T.numpy()
    return np.clip(q + dq, lo, hi)


def polish(robot: CompiledRobot, joint_pos: np.ndarray, targets: np.ndarray, cfg: PolishConfig = PolishConfig()
           ) -> np.ndarray:
    """Damped Gauss–Newton steps from ``joint_pos`` towards the keypoint targets, inside the joint limits.

    Args:
        robot: the ``CompiledRobot``.
        joint_pos: (T, N) starting joint angles [rad or m], robot dof order (the network's output).
        targets: (T, K, 3) scaled human keypoints relative to keypoint 0, robot base frame [m]
            (:func:`gbc_mj.retarget.api.human_targets`).
        cfg: steps and damping.

    Returns:
        (T, N) joint angles inside ``robot.joint_limits``.

    Raises:
        ValueError: shapes do not match the robot.
    """
    q = np.array(joint_pos, dtype=np.float64)
    tgt = np.asarray(targets, dtype=np.float64)
    k = len(robot.mapping_body_ids)
    if q.ndim != 2 or q.shape[1] != len(robot.dof_names) or tgt.shape != (q.shape[0], k, 3):
        raise ValueError(f"polish: joint_pos {q.shape} / targets {tgt.shape} do not match robot {robot.name!r} "
                         f"({len(robot.dof_names)} dofs, {k} keypoints)")
    lim = np.asarray(robot.joint_limits, dtype=np.float64)
    lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.inf)
    hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.inf)
    q = np.clip(q, lo, hi)
    if q.shape[0] == 0 or cfg.steps == 0:
        return q
    plan = _plan(robot)
    target = torch.from_numpy(np.ascontiguousarray(tgt, dtype=np.float32))
    bf = int(cfg.batch_frames)
    with torch.inference_mode():
        for s in range(0, q.shape[0], bf):
            for _ in range(int(cfg.steps)):
                q[s:s + bf] = _step(robot, plan, q[s:s + bf], target[s:s + bf], lo=lo, hi=hi,
                                    damping=float(cfg.damping))
    return q
