"""Self-supervised training of the PoseTransformer against the robot's own kinematics (stage B).

Loss per batch (all keypoints root-relative, robot base frame, metres; upstream-gbc-facts §14.3):
- keypoint: Σ_k w_k ‖FK_k(a(x)) − FK_0(a(x)) − ŝ_k(x)‖² with ŝ the fitted, scaled human joints (precomputed once
  for every training pose: human FK is the expensive part and never changes);
- noise robustness: a fraction of each batch gets N(0, σ²) added to the input pose but keeps its clean target;
- symmetry: ‖a(x) − mirror_robot(a(mirror_human(x)))‖² (robot rules ``CompiledRobot.mirror``; human
  M = diag(−1, 1, 1) in the SMPL frame, i.e. axis-angle (x, −y, −z), with ``BODY_MIRROR_PAIRS`` swapped);
- posture: a small pull towards the default pose for dofs the keypoints do not observe (e.g. wrist roll);
- distillation (optional): MSE to IK labels of the same poses.
Limits need no loss term: the network squashes its output into them.

Data: the given clips, split into train/validation **by clip**, plus their mirrored frames and pose augmentation
(random frames perturbed by Gaussian noise and clipped to anatomical ranges per joint axis). AdamW with linear
warm-up and cosine decay per step. Deterministic for a given seed (single process, seeded torch and numpy).
"""

from __future__ import annotations

import itertools
import logging
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.retarget import DEFAULT_EPOCHS
from gbc_mj.retarget.api import keypoint_error_stats, keypoint_errors
from gbc_mj.retarget.checkpoint import make_meta
from gbc_mj.retarget.fit import ShapeFit, fit_skeleton, human_keypoints_robot_frame
from gbc_mj.retarget.ik import solve_ik
from gbc_mj.retarget.network import NetConfig, PoseTransformer, finite_limits, predict
from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.smpl_joints import BODY_MIRROR_PAIRS
from gbc_mj.types import HumanMotion

_LOG = logging.getLogger(__name__)

# Anatomical ranges of the SMPL local rotation vectors [rad] (lo, hi per x, y, z), body joints 1..21. Generous
# bounds after the joint ROM tables in Winter (2009) and the SMPL pose prior's support: flexion signs follow the
# SMPL frame (x left, y up, z forward): hip flexion is −x, knee flexion +x, left elbow flexion −y.
_R = {
    "hip_l": ((-2.2, 0.6), (-0.8, 0.8), (-0.6, 1.0)), "hip_r": ((-2.2, 0.6), (-0.8, 0.8), (-1.0, 0.6)),
    "spine": ((-0.5, 0.9), (-0.6, 0.6), (-0.5, 0.5)), "knee": ((-0.05, 2.6), (-0.3, 0.3), (-0.3, 0.3)),
    "ankle": ((-0.8, 0.9), (-0.5, 0.5), (-0.5, 0.5)), "toe": ((-0.7, 0.7), (-0.2, 0.2), (-0.2, 0.2)),
    "neck": ((-0.8, 0.8), (-0.9, 0.9), (-0.6, 0.6)), "collar": ((-0.4, 0.4), (-0.5, 0.5), (-0.5, 0.5)),
    "shoulder": ((-1.8, 1.8), (-1.8, 1.8), (-1.8, 1.8)),
    "elbow_l": ((-0.6, 0.6), (-2.7, 0.1), (-0.6, 0.6)), "elbow_r": ((-0.6, 0.6), (-0.1, 2.7), (-0.6, 0.6)),
    "wrist": ((-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0)),
}
_JOINT_RANGE_KEYS = ("hip_l", "hip_r", "spine", "knee", "knee", "spine", "ankle", "ankle", "spine", "toe", "toe",
                     "neck", "collar", "collar", "neck", "shoulder", "shoulder", "elbow_l", "elbow_r", "wrist",
                     "wrist")
HUMAN_POSE_RANGES = np.array([_R[k] for k in _JOINT_RANGE_KEYS])  # (21, 3, 2) [rad]


@dataclass(frozen=True)
class TrainConfig:
    """Trainer settings; defaults sized for a 2-core CPU (a few minutes per robot)."""

    # Passes over the training poses; None = no epoch limit: ``max_seconds`` alone decides when to stop.
    epochs: int | None = DEFAULT_EPOCHS
    batch_size: int = 512  # frames per step
    lr: float = 3e-3  # AdamW base rate (upstream 1e-3 for its larger model)
    min_lr: float = 1e-5  # end of the cosine (upstream default)
    warmup_frac: float = 0.05  # fraction of steps of linear warm-up
    weight_decay: float = 0.01  # AdamW default (upstream)
    val_fraction: float = 0.2  # clips held out for validation
    augment_factor: float = 3.0  # augmented poses per real (and mirrored) training pose
    augment_sigma: float = 0.3  # [rad] Gaussian perturbation of augmented poses
    # Shares of the augmented poses: uniform draws mixed into real poses, and limb groups of different frames
    # combined; measured on CMU BVH (G1, 240-300 s runs): no augmentation 8.5 cm -> FK features 4.4 -> uniform
    # mixing 3.9 -> both ~3.7 cm mean, procedural held-out clips ~0.7-0.9 cm throughout.
    augment_uniform_frac: float = 0.3
    augment_shuffle_frac: float = 0.35
    mirror_data: bool = True  # add mirrored training frames (they are valid human poses)
    noise_sigma: float = 0.03  # [rad] input noise for robustness (upstream disturbance uses 0.1 on raw AMASS)
    noise_fraction: float = 0.25  # fraction of each batch that gets input noise
    sym_weight: float = 0.05  # symmetry loss weight [m²/rad²]: keypoint loss dominates
    sym_fraction: float = 0.25  # fraction of each batch used for the symmetry term
    posture_weight: float = 1e-4  # pull to the default pose [m²/rad²], for unobserved dofs
    distill_weight: float = 0.0  # IK-label MSE weight [m²/rad²] (0 = off)
    seed: int = 0
    progress: bool = True  # tqdm bar on stderr
    # Wall-time budget [s] of the whole call. With ``epochs=None`` training runs until it is spent and the
    # learning-rate schedule spans it; with both, whichever ends first (the schedule follows the earlier end).
    max_seconds: float | None = None
    net: NetConfig = field(default_factory=NetConfig)


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train_network` returns: the network, checkpoint metadata and the summary numbers."""

    net: PoseTransformer
    meta: dict[str, Any]
    train_clips: int
    val_clips: int
    val_keypoint_error_cm: dict[str, float]
    seconds: float
    losses: list[float]  # mean loss per epoch
    initial_loss: float  # loss of the first batch before any update


def mirror_human_pose(pose: np.ndarray | torch.Tensor) -> Any:
    """Mirror (..., 21, 3) SMPL body axis-angle poses left/right: M·R·M with M = diag(−1, 1, 1), pairs swapped."""
    sign = np.array([1.0, -1.0, -1.0])
    perm = np.arange(21)
    for a, b in BODY_MIRROR_PAIRS:
        perm[a - 1], perm[b - 1] = b - 1, a - 1
    if isinstance(pose, torch.Tensor):
        return pose[..., torch.as_tensor(perm), :] * torch.as_tensor(sign, dtype=pose.dtype)
    return np.asarray(pose)[..., perm, :] * sign


_LIMB_GROUPS = ((1, 4, 7, 10), (2, 5, 8, 11), (3, 6, 9, 12, 15), (13, 16, 18, 20), (14, 17, 19, 21))  # SMPL ids


def augment_poses(base: np.ndarray, count: int, rng: np.random.Generator, sigma: float, *,
                  uniform_frac: float = 0.0, shuffle_frac: float = 0.0) -> np.ndarray:
    """``count`` poses (count, 21, 3): random rows of ``base`` + N(0, σ²), clipped to :data:`HUMAN_POSE_RANGES`;
    a ``uniform_frac`` share instead mixes, per joint, a real pose's rotation or a uniform draw within the ranges
    (half of the joints each), which covers poses the procedural clips never show."""
    if count <= 0 or len(base) == 0:
        return np.zeros((0, 21, 3))
    n_shuf = int(round(shuffle_frac * count))
    if n_shuf:
        # each limb group (legs, spine + head, arms) from an independent random real frame, then perturbed:
        # realistic joint rotations in combinations the clips never show (walking legs with waving arms)
        shuf = np.empty((n_shuf, 21, 3))
        for g in _LIMB_GROUPS:
            cols = [j - 1 for j in g]
            shuf[:, cols] = base[rng.integers(0, len(base), size=n_shuf)][:, cols]
        rest = augment_poses(base, count - n_shuf, rng, sigma,
                             uniform_frac=uniform_frac * count / max(count - n_shuf, 1))
        return np.concatenate((rest, augment_poses(shuf, n_shuf, rng, sigma)))
    n_uni = int(round(min(uniform_frac, 1.0) * count))
    if n_uni:
        lo, hi = HUMAN_POSE_RANGES[..., 0], HUMAN_POSE_RANGES[..., 1]
        uni = lo + (hi - lo) * rng.uniform(size=(n_uni, 21, 3))
        real = base[rng.integers(0, len(base), size=n_uni)]
        keep = rng.uniform(size=(n_uni, 21, 1)) < 0.5
        mixed = np.where(keep, real, uni)
        return np.concatenate((augment_poses(base, count - n_uni, rng, sigma), mixed))
    idx = rng.integers(0, len(base), size=count)
    # per-sample noise scale so some poses stay close to real ones and some move far
    scale = rng.uniform(0.3, 1.5, size=(count, 1, 1)) * sigma
    p = base[idx] + rng.normal(size=(count, 21, 3)) * scale
    lo, hi = HUMAN_POSE_RANGES[..., 0], HUMAN_POSE_RANGES[..., 1]
    return np.clip(p, np.minimum(lo, base[idx]), np.maximum(hi, base[idx]))


def split_clips(n: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Deterministic by-clip split: (train indices, validation indices); no validation with < 2 clips."""
    order = np.random.default_rng(seed).permutation(n).tolist()
    n_val = int(round(n * val_fraction)) if n >= 2 else 0
    n_val = min(max(n_val, 1 if n >= 2 and val_fraction > 0 else 0), n - 1) if n >= 2 else 0
    return sorted(order[n_val:]), sorted(order[:n_val])


def _lr_at(progress: float, cfg: TrainConfig) -> float:
    """Warm-up then cosine at training progress in [0, 1] (steps done / total, or time used / max_seconds)."""
    w = max(cfg.warmup_frac, 1e-6)
    if progress < w:
        return cfg.lr * max(progress, 1e-3) / w
    frac = (progress - w) / max(1e-9, 1.0 - w)
    return cfg.min_lr + (cfg.lr - cfg.min_lr) * 0.5 * (1.0 + math.cos(math.pi * min(frac, 1.0)))


def _poses_of(clips: Sequence[HumanMotion]) -> np.ndarray:
    if not clips:
        return np.zeros((0, 21, 3))
    return np.concatenate([np.asarray(c.pose_body_aa) for c in clips]).reshape(-1, 21, 3)


def evaluate(net: PoseTransformer, robot: CompiledRobot, poses: np.ndarray, targets: np.ndarray) -> dict[str, float]:
    """Keypoint error stats [cm] of ``net`` on poses (T, 21, 3) with targets (T, K, 3)."""
    q = predict(net, poses.reshape(-1, 63))
    return keypoint_error_stats(keypoint_errors(robot, q, targets))


def train_network(robot: CompiledRobot, clips: Sequence[HumanMotion], cfg: TrainConfig = TrainConfig(), *,
                  skeleton: Skeleton | None = None, clip_names: Sequence[str] | None = None,
                  body_model: Any = None) -> TrainResult:
    """Train a PoseTransformer for ``robot`` on ``clips``.

    Args:
        robot: the ``CompiledRobot``.
        clips: human clips (resampled); split by clip into train/validation.
        cfg: trainer settings.
        skeleton: the human skeleton the targets are built on (built-in 1.70 m when None; a clip's own
            ``rest_joints_smpl`` is used for that clip's targets).
        clip_names: names recorded in the checkpoint metadata.
        body_model: optional ``BodyModel``: the betas are fitted with the scale (upstream stage A).

    Returns:
        A :class:`TrainResult`.

    Raises:
        InvalidMotion: no clips / no frames. ConfigError: bad config.
    """
    t_start = time.perf_counter()
    _check_train_inputs(clips, cfg)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    base_sk = skeleton or builtin_skeleton()
    fk = TorchFK(robot, torch.float32)
    fit = fit_skeleton(robot, base_sk, fk=TorchFK(robot, torch.float64), body_model=body_model)
    hidx = np.asarray(robot.mapping_human_idx)
    tr_idx, va_idx = split_clips(len(clips), cfg.val_fraction, cfg.seed)

    def targets_for(cs: Sequence[HumanMotion]) -> np.ndarray:
        out = []
        for c in cs:
            sk = Skeleton.from_motion(c, base_sk)
            f = fit if sk is base_sk else fit_skeleton(robot, sk, fk=TorchFK(robot, torch.float64),
                                                       body_model=body_model)
            out.append(human_keypoints_robot_frame(c.pose_body_aa, f.skeleton, hidx, f.scale))
        return np.concatenate(out) if out else np.zeros((0, len(hidx), 3))

    train_c = [clips[i] for i in tr_idx]
    val_c = [clips[i] for i in va_idx]
    poses, tgt = _training_set(_poses_of(train_c), targets_for(train_c), cfg, rng, fit=fit, hidx=hidx)
    x_all = torch.as_tensor(poses.reshape(-1, 63), dtype=torch.float32)
    y_all = torch.as_tensor(tgt, dtype=torch.float32)
    labels = _ik_labels(robot, tgt, len(poses)) if cfg.distill_weight > 0 else None

    lim = finite_limits(robot.joint_limits)
    net = PoseTransformer(lim, cfg.net, init_pose=np.asarray(robot.default_joint_pos),
                          skeleton_rest=fit.skeleton.rest_joints_smpl * fit.scale)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=cfg.weight_decay)
    run = _Loop(net=net, opt=opt, fk=fk, x_all=x_all, y_all=y_all, terms=_LossTerms.of(robot, labels), cfg=cfg,
                t_start=t_start)
    run.fit(robot.name)
    net.eval()
    if val_c:
        stats = evaluate(net, robot, _poses_of(val_c), targets_for(val_c))
    else:
        _LOG.warning("train: fewer than 2 clips, no held-out clip; validation error is on the training clip")
        stats = evaluate(net, robot, _poses_of(train_c), targets_for(train_c))
    seconds = time.perf_counter() - t_start
    names = list(clip_names) if clip_names is not None else [c.source_path for c in clips]
    losses = run.losses
    meta = make_meta(robot, cfg.net, scale=fit.scale, trans_scale=fit.trans_scale,
                     skeleton_rest=fit.skeleton.rest_joints_smpl, extra={
                         "train": {"epochs": run.epochs_run, "max_epochs": cfg.epochs,
                                   "max_seconds": cfg.max_seconds,
                                   "stopped_by": "max_seconds" if run.stopped else "epochs", "final_lr": run.lr,
                                   "seed": cfg.seed, "steps": run.step, "distill_weight": cfg.distill_weight,
                                   "train_clips": [names[i] for i in tr_idx], "val_clips": [names[i] for i in va_idx],
                                   "train_poses": int(run.n), "val_keypoint_error_cm": stats,
                                   "seconds": seconds, "final_loss": losses[-1] if losses else None}})
    return TrainResult(net, meta, len(tr_idx), len(va_idx), stats, seconds, losses, run.initial_loss)


def _check_train_inputs(clips: Sequence[HumanMotion], cfg: TrainConfig) -> None:
    if not clips:
        raise InvalidMotion("train: no motion clips with usable frames were given")
    if (cfg.epochs is not None and cfg.epochs < 1) or cfg.batch_size < 1:
        raise ConfigError(f"train: epochs and batch_size must be >= 1 (got {cfg.epochs}, {cfg.batch_size})")
    if cfg.max_seconds is not None and not (math.isfinite(cfg.max_seconds) and cfg.max_seconds > 0):
        raise ConfigError(f"train: max_seconds must be a number of seconds > 0 (got {cfg.max_seconds})")
    if cfg.epochs is None and cfg.max_seconds is None:
        raise ConfigError("train: epochs=None (no epoch limit) needs max_seconds (a time budget)")


def _training_set(poses: np.ndarray, tgt: np.ndarray, cfg: TrainConfig, rng: np.random.Generator, *,
                  fit: ShapeFit, hidx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The training poses (P, 21, 3) and keypoint targets (P, K, 3): the clips' frames, their mirror images
    (``mirror_data``) and the augmented poses (``augment_factor``)."""
    if cfg.mirror_data:
        mp = mirror_human_pose(poses)
        poses = np.concatenate((poses, mp))
        tgt = np.concatenate((tgt, human_keypoints_robot_frame(mp, fit.skeleton, hidx, fit.scale)))
    n_aug = int(cfg.augment_factor * len(poses))
    if n_aug:
        ap = augment_poses(poses, n_aug, rng, cfg.augment_sigma, uniform_frac=cfg.augment_uniform_frac,
                           shuffle_frac=cfg.augment_shuffle_frac)
        poses = np.concatenate((poses, ap))
        tgt = np.concatenate((tgt, human_keypoints_robot_frame(ap, fit.skeleton, hidx, fit.scale)))
    if len(poses) == 0:
        raise InvalidMotion("train: the training clips have no frames")
    return poses, tgt


def _ik_labels(robot: CompiledRobot, tgt: np.ndarray, n_poses: int) -> torch.Tensor:
    """IK-reference joint angles of every training pose (the distillation labels)."""
    _LOG.info("train: computing IK labels for %d poses", n_poses)
    lab = solve_ik(TorchFK(robot, torch.float64), tgt, weights=np.asarray(robot.mapping_weights),
                   joint_limits=np.asarray(robot.joint_limits), default_pose=robot.default_joint_pos)
    return torch.as_tensor(lab, dtype=torch.float32)


@dataclass(frozen=True)
class _LossTerms:
    """The fixed tensors of the loss: keypoint weights (mean 1), the mirror permutation and signs of the dofs,
    the default pose, the IK labels (None without distillation)."""

    w: torch.Tensor
    m_perm: torch.Tensor
    m_sign: torch.Tensor
    q_def: torch.Tensor
    labels: torch.Tensor | None

    @staticmethod
    def of(robot: CompiledRobot, labels: torch.Tensor | None) -> _LossTerms:
        w = torch.as_tensor(np.array(robot.mapping_weights, np.float64), dtype=torch.float32)
        w = w / w.mean()
        m_perm = torch.as_tensor(np.array(robot.mirror.perm, np.int64))
        m_sign = torch.as_tensor(np.array(robot.mirror.sign, np.float64), dtype=torch.float32)
        q_def = torch.as_tensor(np.array(robot.default_joint_pos), dtype=torch.float32)
        return _LossTerms(w, m_perm, m_sign, q_def, labels)


class _Loop:
    """The training loop: epochs of shuffled batches until ``epochs`` or ``max_seconds`` ends it, and what it
    did (steps, epochs, per-epoch losses, the first batch's loss, the last learning rate, whether time ran out).
    """

    def __init__(self, *, net: PoseTransformer, opt: torch.optim.Optimizer, fk: TorchFK, x_all: torch.Tensor,
                 y_all: torch.Tensor, terms: _LossTerms, cfg: TrainConfig, t_start: float) -> None:
        self.net, self.opt, self.fk, self.x_all, self.y_all, self.terms, self.cfg = net, opt, fk, x_all, y_all, \
            terms, cfg
        self.t_start = t_start
        self.n = x_all.shape[0]
        self.steps_per_epoch = max(1, math.ceil(self.n / cfg.batch_size))
        self.total = None if cfg.epochs is None else cfg.epochs * self.steps_per_epoch
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.losses: list[float] = []
        self.bar: Any = None
        self.step = 0
        self.initial_loss = float("nan")
        self.stopped = False
        self.lr = cfg.lr
        self.epochs_run = 0
        self.t_loop = 0.0
        self.budget: float | None = None

    def fit(self, robot_name: str) -> None:
        cfg = self.cfg
        if cfg.progress:
            self.bar = tqdm(total=self.total, desc=f"train {robot_name}", unit="step", file=sys.stderr, leave=False)
        self.t_loop = time.perf_counter()
        # The schedule spans the part of the budget left once the data is ready (fit, targets, labels).
        self.budget = None if cfg.max_seconds is None else max(cfg.max_seconds - (self.t_loop - self.t_start), 1e-9)
        self.net.train()
        for _epoch in itertools.count() if cfg.epochs is None else range(cfg.epochs):
            self._epoch()
            if self.stopped:
                _LOG.info("train: stopped after %.0f s (max_seconds)", cfg.max_seconds)
                break
        if self.bar is not None:
            self.bar.close()

    def _epoch(self) -> None:
        cfg, bar = self.cfg, self.bar
        self.epochs_run += 1
        perm = torch.randperm(self.n, generator=self.gen)
        ep_loss = 0.0
        for s in range(self.steps_per_epoch):
            bi = perm[s * cfg.batch_size:(s + 1) * cfg.batch_size]
            ep_loss += self._step(bi)
            self.step += 1
            if bar is not None:
                bar.update(1)
            if cfg.max_seconds is not None and time.perf_counter() - self.t_start > cfg.max_seconds:
                self.stopped = True
                break
        self.losses.append(ep_loss / max(1, s + 1))
        if bar is not None:
            bar.set_postfix(loss=f"{self.losses[-1]:.2e}")

    def _step(self, bi: torch.Tensor) -> float:
        """One optimiser step on the batch ``bi``; returns its loss."""
        cfg, net, terms, gen, step = self.cfg, self.net, self.terms, self.gen, self.step
        x = self.x_all[bi]
        y = self.y_all[bi]
        b = x.shape[0]
        n_noise = int(cfg.noise_fraction * b)
        if n_noise and cfg.noise_sigma > 0:
            x = torch.cat((x[:n_noise] + cfg.noise_sigma * torch.randn(n_noise, 63, generator=gen),
                           x[n_noise:]))
        progress = 0.0 if self.total is None else step / self.total
        if self.budget is not None:  # anneal on time too, so a run that the budget ends still ends at min_lr
            # at the time this step will end (one mean step from now): on a loaded machine a step can take a
            # good part of a short budget, and the last one must not run at mid-schedule
            used = time.perf_counter() - self.t_loop
            progress = max(progress, (used + (used / step if step else 0.0)) / self.budget)
        self.lr = lr = _lr_at(progress, cfg)
        for g in self.opt.param_groups:
            g["lr"] = lr
        q = net(x)
        kp = self.fk.keypoints(q)
        w = terms.w
        if step == 0:
            with torch.no_grad():
                self.initial_loss = float((((kp - kp[:, :1]) - y).pow(2).sum(-1) * w).mean())
        rel = kp - kp[:, :1]
        loss = ((rel - y).pow(2).sum(-1) * w).mean()
        if cfg.posture_weight > 0:
            loss = loss + cfg.posture_weight * (q - terms.q_def).pow(2).mean()
        n_sym = int(cfg.sym_fraction * b)
        if cfg.sym_weight > 0 and n_sym:
            xm = mirror_human_pose(x[-n_sym:].reshape(n_sym, 21, 3)).reshape(n_sym, 63)
            qm = net(xm)
            loss = loss + cfg.sym_weight * (q[-n_sym:] - terms.m_sign * qm[:, terms.m_perm]).pow(2).mean()
        if terms.labels is not None:
            loss = loss + cfg.distill_weight * (q - terms.labels[bi]).pow(2).mean()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return float(loss.detach())


def shape_fit_of(robot: CompiledRobot, skeleton: Skeleton | None = None) -> ShapeFit:
    """The shape fit the trainer uses for ``skeleton`` (built-in when None)."""
    return fit_skeleton(robot, skeleton or builtin_skeleton(), fk=TorchFK(robot, torch.float64))
