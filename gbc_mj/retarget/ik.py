"""IK reference retargeter: batched Levenberg–Marquardt on the torch FK, hard limits, velocity limits, warm starts.

Why this and not mink: the objective here is a small dense least-squares problem per frame (K ≤ ~20 keypoints × 3,
N ≤ ~30 dofs) whose analytic Jacobian the torch FK gives for every frame of a batch at once
(:meth:`TorchFK.keypoints_and_jacobian`), so one LM iteration for hundreds of frames costs about as much as one
frame's QP in mink (which builds a MuJoCo Jacobian per task and calls a QP solver per frame). LM on the exact
root-relative keypoint error converges in a few iterations from a warm start, it is the same loss the network is
trained on (so it is the right accuracy oracle), and box constraints are enforced exactly by projection.

Warm starts frame to frame are kept while batching: the clip is cut into S contiguous segments solved side by side;
within a segment frame t starts from frame t−1's solution (few iterations) and is boxed by the joint-velocity limits
``|q_t − q_{t−1}| ≤ v_max·dt``; each segment's first frame is solved cold (more iterations). A final sequential
projection pass enforces the velocity limits across segment boundaries too, so the result always satisfies both
the joint limits and the velocity limits.

The per-frame mink baselines the benchmark compares with live in :mod:`baselines`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import torch

from gbc_mj.retarget.torch_fk import TorchFK

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class IKConfig:
    """Settings of :func:`solve_ik`."""

    iters_cold: int = 40  # LM iterations for a segment's first frame (from the init pose)
    iters_warm: int = 4  # per warm-started frame (LM converges in a few steps from the previous frame)
    damping: float = 1e-4  # LM damping λ [m²] added to JᵀWJ; small: the problem is well scaled in metres
    posture_weight: float = 1e-4  # pull towards the previous frame / init [m²/rad²]: fixes redundant dofs
    segment_frames: int = 10  # frames per warm-started segment (0.2 s at 50 fps): fewer sequential steps
    enforce_velocity: bool = True  # box each frame by the joint-velocity limits of the robot
    velocity_margin: float = 1.0  # multiplies the velocity limits [-]


def _lm_iterations(fk: TorchFK, q: torch.Tensor, target: torch.Tensor, w: torch.Tensor, *, lo: torch.Tensor,
                   hi: torch.Tensor, q_ref: torch.Tensor, iters: int, cfg: IKConfig) -> torch.Tensor:
    """Projected LM: q (B, N), target (B, K, 3) root-relative, w (K,), lo/hi (B, N) boxes."""
    n = q.shape[1]
    eye = torch.eye(n, dtype=q.dtype)
    sw = w[None, :, None, None]
    for _ in range(iters):
        kp, jac = fk.keypoints_and_jacobian(q)
        r = (kp - kp[:, :1]) - target  # (B, K, 3)
        jr = jac - jac[:, :1]  # (B, K, 3, N)
        jw = (jr * sw).flatten(1, 2)  # (B, 3K, N) weighted
        jf = jr.flatten(1, 2)
        h = jf.transpose(1, 2) @ jw + (cfg.damping + cfg.posture_weight) * eye
        g = (jw.transpose(1, 2) @ r.flatten(1, 2)[..., None])[..., 0] + cfg.posture_weight * (q - q_ref)
        dq = torch.linalg.solve(h, -g[..., None])[..., 0]
        q = torch.minimum(torch.maximum(q + dq, lo), hi)
    return q


def _weighted_error(fk: TorchFK, q: torch.Tensor, target: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """(B,) weighted sum of squared root-relative keypoint errors [m²]."""
    with torch.no_grad():
        kp = fk.keypoints(q)
        return (((kp - kp[:, :1]) - target).pow(2).sum(-1) * w).sum(-1)


def velocity_project(q: np.ndarray, vel_limits: np.ndarray, dt: float, limits: np.ndarray) -> np.ndarray:
    """Sequentially clip q_t into [q_{t−1} − v·dt, q_{t−1} + v·dt] ∩ limits (nan limits = unbounded)."""
    out = np.array(q, dtype=np.float64, copy=True)
    v = np.where(np.isfinite(vel_limits), vel_limits, np.inf) * dt
    lo, hi = limits[:, 0], limits[:, 1]
    for t in range(1, out.shape[0]):
        out[t] = np.clip(out[t], np.maximum(out[t - 1] - v, lo), np.minimum(out[t - 1] + v, hi))
    return out


@dataclass(frozen=True)
class _Problem:
    """One solve's fixed parts: FK, targets (T, K, 3), weights, joint limits, per-frame steps (None: no
    velocity limits) and settings."""

    fk: TorchFK
    tgt: torch.Tensor
    w: torch.Tensor
    lo: torch.Tensor
    hi: torch.Tensor
    vstep: torch.Tensor | None
    cfg: IKConfig


def _chain(p: _Problem, idx: np.ndarray, seg_ids: np.ndarray, start_q: torch.Tensor, out: torch.Tensor, *,
           cold: bool) -> None:
    """Solve the segments ``seg_ids`` (rows of the frame table ``idx``) frame by frame into ``out``, the first
    frame from ``start_q``, each next one from the previous (within the velocity steps)."""
    fk, w, lo_t, hi_t, vstep, cfg = p.fk, p.w, p.lo, p.hi, p.vstep, p.cfg
    prev: torch.Tensor | None = None
    for i in range(idx.shape[1]):
        frames = torch.as_tensor(idx[seg_ids, i])
        if prev is None:
            q0 = start_q
            lo, hi = lo_t.expand_as(q0), hi_t.expand_as(q0)
            q = _lm_iterations(fk, q0, p.tgt[frames], w, lo=lo, hi=hi, q_ref=q0,
                               iters=cfg.iters_cold if cold else cfg.iters_warm, cfg=cfg)
        else:
            if vstep is not None:
                lo, hi = torch.maximum(lo_t, prev - vstep), torch.minimum(hi_t, prev + vstep)
            else:
                lo, hi = lo_t.expand_as(prev), hi_t.expand_as(prev)
            q = _lm_iterations(fk, prev.clone(), p.tgt[frames], w, lo=lo, hi=hi, q_ref=prev,
                               iters=cfg.iters_warm, cfg=cfg)
        out[frames] = q
        prev = q


def solve_ik(fk: TorchFK, targets: np.ndarray, *, weights: np.ndarray, joint_limits: np.ndarray,
             velocity_limits: np.ndarray | None = None, dt: float = 0.02, q_init: np.ndarray | None = None,
             default_pose: np.ndarray | None = None, cfg: IKConfig = IKConfig()) -> np.ndarray:
    """Joint angles that reproduce root-relative keypoint targets.

    Args:
        fk: TorchFK of the robot (float64 recommended) with its mapping keypoints.
        targets: (T, K, 3) [m] scaled human keypoints relative to keypoint 0, robot base frame.
        weights: (K,) keypoint weights.
        joint_limits: (N, 2) [rad] hard limits (±inf allowed).
        velocity_limits: (N,) [rad/s] (nan/inf = none), enforced between consecutive frames.
        dt: frame period [s].
        q_init: (T, N) initial guesses (e.g. the network output); else ``default_pose`` for every frame.
        default_pose: (N,) used without q_init (zeros when None).
        cfg: solver settings.

    Returns:
        (T, N) joint angles inside the limits (and the velocity limits when enabled).
    """
    tgt = np.asarray(targets, dtype=np.float64)
    t_len, _, _ = tgt.shape
    n = fk.num_dofs
    lim = np.array(joint_limits, dtype=np.float64)  # a writable copy (torch views it)
    dtype = fk.dtype
    if q_init is None:
        p0 = np.zeros(n) if default_pose is None else np.asarray(default_pose, np.float64)
        q_init = np.broadcast_to(p0, (t_len, n))
    q_init = np.clip(np.asarray(q_init, np.float64), lim[:, 0], lim[:, 1])
    seg = max(1, int(cfg.segment_frames))
    s_num = max(1, math.ceil(t_len / seg))
    seg_len = math.ceil(t_len / s_num)
    idx = np.minimum(np.arange(s_num * seg_len).reshape(s_num, seg_len), t_len - 1)
    w = torch.as_tensor(np.array(weights, np.float64), dtype=dtype)
    lo_t = torch.as_tensor(lim[:, 0], dtype=dtype)
    hi_t = torch.as_tensor(lim[:, 1], dtype=dtype)
    if velocity_limits is not None and cfg.enforce_velocity:
        vl = np.asarray(velocity_limits, np.float64) * cfg.velocity_margin
        vstep = torch.as_tensor(np.where(np.isfinite(vl), vl * dt, np.inf), dtype=dtype)
    else:
        vstep = None
    tgt_t = torch.as_tensor(tgt, dtype=dtype)
    init_t = torch.as_tensor(q_init, dtype=dtype)
    out = torch.empty(t_len, n, dtype=dtype)
    prob = _Problem(fk=fk, tgt=tgt_t, w=w, lo=lo_t, hi=hi_t, vstep=vstep, cfg=cfg)

    def chain(seg_ids: np.ndarray, start_q: torch.Tensor, cold: bool) -> None:
        _chain(prob, idx, seg_ids, start_q, out, cold=cold)

    all_segs = np.arange(s_num)
    # Cold starts: LM from several initial poses at once (the given init, the default pose, all zeros), the best
    # fit per frame wins; this avoids most wrong local minima (flipped elbows, crossed arms) at segment starts.
    first = torch.as_tensor(idx[:, 0])
    cands = [init_t[first], torch.as_tensor(np.clip(np.broadcast_to(
        np.zeros(n) if default_pose is None else np.asarray(default_pose, np.float64), (s_num, n)),
        lim[:, 0], lim[:, 1]), dtype=dtype), torch.clamp(torch.zeros(s_num, n, dtype=dtype), lo_t, hi_t)]
    c0 = torch.cat(cands)
    cq = _lm_iterations(fk, c0, tgt_t[first].repeat(len(cands), 1, 1), w, lo=lo_t.expand_as(c0),
                        hi=hi_t.expand_as(c0), q_ref=c0, iters=cfg.iters_cold, cfg=cfg)
    cerr = _weighted_error(fk, cq, tgt_t[first].repeat(len(cands), 1, 1), w).reshape(len(cands), s_num)
    best = cerr.argmin(0)
    start_q = cq.reshape(len(cands), s_num, n)[best, torch.arange(s_num)]
    chain(all_segs, start_q, cold=False)
    if s_num > 1:
        # A cold start can land in another local minimum (e.g. an elbow flipped); where continuing from the
        # previous segment's last frame fits a segment's first frame better, that segment is solved again from it.
        starts = torch.as_tensor(idx[1:, 0])
        cand_init = out[torch.as_tensor(idx[:-1, -1])]
        cand = _lm_iterations(fk, cand_init.clone(), tgt_t[starts], w, lo=lo_t.expand_as(cand_init),
                              hi=hi_t.expand_as(cand_init), q_ref=cand_init, iters=cfg.iters_warm, cfg=cfg)
        redo = (_weighted_error(fk, cand, tgt_t[starts], w) < 0.8 * _weighted_error(fk, out[starts], tgt_t[starts], w)
                ).numpy()
        if redo.any():
            chain(all_segs[1:][redo], cand_init[torch.as_tensor(redo)], cold=False)
    res = out.numpy().astype(np.float64)
    if vstep is not None:
        res = velocity_project(res, np.asarray(velocity_limits, np.float64) * cfg.velocity_margin, dt, lim)
    return res
