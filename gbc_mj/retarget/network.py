"""PoseTransformer: one frame of SMPL+H body pose -> robot joint angles, inside the joint limits by construction.

Architecture after upstream GBC (upstream-gbc-facts §14.1): per-joint features (B, J, C) are mixed along the joint
axis by a linear J -> V layer into V "virtual-joint" tokens of width C, embedded C -> d_model with a learnable
positional embedding, run through a post-norm Transformer encoder, mean-pooled, and projected to N outputs. Two
departures, both for accuracy per FLOP on one CPU core: the per-joint features are the axis-angle *plus* the 9
rotation-matrix entries (the matrix is a smooth function of the pose, the axis-angle is not near π), and the output
is squashed into the joint limits, ``q = lo + (hi - lo) · sigmoid(z)``, so it can never leave them.

The default size (16 tokens, d_model 32, 2 layers, feed-forward 64) was chosen by measurement: the upstream size
(256 tokens, d 64, 4 layers, ff 2048: 0.64 GFLOP/frame) runs at a few hundred frames/s on one core; this one runs
at > 20,000 frames/s on one core (validation/reports/bench_retarget.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

NUM_BODY_POSE_JOINTS = 21  # SMPL body joints 1..21 (the root is not an input)


@dataclass(frozen=True)
class NetConfig:
    """Size of the PoseTransformer. Defaults measured on one CPU core (see module docstring)."""

    num_tokens: int = 16  # virtual-joint tokens (upstream 256); 16 keeps attention cheap on one core
    d_model: int = 32  # token width (upstream 64)
    num_heads: int = 4
    num_layers: int = 2  # upstream 4
    dim_ff: int = 64  # upstream 2048 (PyTorch default), which dominates upstream's FLOPs
    dropout: float = 0.0  # no dropout: the model is small and trained on dense augmented data
    features: str = "aa+rotmat"  # "aa" = upstream's 3 axis-angle numbers per joint; "aa+rotmat" adds 9 matrix entries
    head_hidden: int = 64  # hidden width of the output MLP (0 = a single linear layer as upstream)

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> NetConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})  # type: ignore[arg-type]


def axis_angle_to_mat(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues (..., 3) [rad] -> (..., 3, 3), smooth at 0 (Taylor terms)."""
    theta2 = (aa * aa).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2 + 1e-12)
    small = theta2 < 1e-8
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / (theta2 + 1e-12))
    x, y, z = aa.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack((zero, -z, y, z, zero, -x, -y, x, zero), dim=-1).reshape(aa.shape[:-1] + (3, 3))
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device)
    return eye + a[..., None] * k + b[..., None] * (k @ k)


class PoseTransformer(nn.Module):
    """(B, 21·3) body axis-angle -> (B, N) joint angles in [lo, hi].

    Args:
        joint_limits: (N, 2) [rad] lower/upper limits (finite).
        cfg: network size.
        init_pose: (N,) output at zero logits... the initial output for any input is this pose (clamped into the
            limits), so training starts from the robot's default posture instead of mid-range.
    """

    def __init__(self, joint_limits: np.ndarray, cfg: NetConfig = NetConfig(),
                 init_pose: np.ndarray | None = None) -> None:
        super().__init__()
        lim = np.asarray(joint_limits, dtype=np.float64)
        if lim.ndim != 2 or lim.shape[1] != 2 or not np.isfinite(lim).all() or (lim[:, 1] <= lim[:, 0]).any():
            raise ValueError(f"joint_limits must be finite (N, 2) with lo < hi, got shape {lim.shape}")
        self.cfg = cfg
        n = lim.shape[0]
        self.num_dofs = n
        self.register_buffer("lo", torch.as_tensor(lim[:, 0], dtype=torch.float32))
        self.register_buffer("span", torch.as_tensor(lim[:, 1] - lim[:, 0], dtype=torch.float32))
        c = 3 if cfg.features == "aa" else 12
        if cfg.features not in ("aa", "aa+rotmat"):
            raise ValueError(f"NetConfig.features must be 'aa' or 'aa+rotmat', got {cfg.features!r}")
        self.in_feat = c
        self.joint_mix = nn.Linear(NUM_BODY_POSE_JOINTS, cfg.num_tokens)
        self.embed = nn.Linear(c, cfg.d_model)
        self.pos_emb = nn.Parameter(torch.zeros(1, cfg.num_tokens, cfg.d_model))
        layer = nn.TransformerEncoderLayer(cfg.d_model, cfg.num_heads, cfg.dim_ff, cfg.dropout, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.num_layers, enable_nested_tensor=False)
        if cfg.head_hidden > 0:
            self.head = nn.Sequential(nn.Linear(cfg.d_model, cfg.head_hidden), nn.GELU(),
                                      nn.Linear(cfg.head_hidden, n))
        else:
            self.head = nn.Sequential(nn.Linear(cfg.d_model, n))
        last = self.head[-1]
        assert isinstance(last, nn.Linear)
        with torch.no_grad():
            last.weight.mul_(0.1)
            p0 = np.zeros(n) if init_pose is None else np.asarray(init_pose, dtype=np.float64)
            frac = np.clip((p0 - lim[:, 0]) / (lim[:, 1] - lim[:, 0]), 0.02, 0.98)
            last.bias.copy_(torch.as_tensor(np.log(frac / (1.0 - frac)), dtype=torch.float32))

    def features(self, pose_aa: torch.Tensor) -> torch.Tensor:
        """(B, 63) -> (B, 21, C) per-joint features."""
        aa = pose_aa.reshape(pose_aa.shape[0], NUM_BODY_POSE_JOINTS, 3)
        if self.in_feat == 3:
            return aa
        m = axis_angle_to_mat(aa).flatten(-2)
        return torch.cat((aa, m), dim=-1)

    def logits(self, pose_aa: torch.Tensor) -> torch.Tensor:
        f = self.features(pose_aa)  # (B, J, C)
        tok = self.joint_mix(f.transpose(1, 2)).transpose(1, 2)  # (B, V, C)
        h = self.embed(tok) + self.pos_emb
        h = self.encoder(h)
        return self.head(h.mean(dim=1))

    def forward(self, pose_aa: torch.Tensor) -> torch.Tensor:
        """(B, 63) body axis-angle [rad] -> (B, N) joint angles [rad], strictly inside the limits."""
        return self.lo + self.span * torch.sigmoid(self.logits(pose_aa))


def flops_per_frame(cfg: NetConfig, num_dofs: int) -> float:
    """Approximate multiply-adds ×2 per frame (for the benchmark report)."""
    v, d, f, c = cfg.num_tokens, cfg.d_model, cfg.dim_ff, (3 if cfg.features == "aa" else 12)
    mac = NUM_BODY_POSE_JOINTS * v * c + v * c * d
    per_layer = v * (4 * d * d + 2 * d * f) + 2 * v * v * d
    mac += cfg.num_layers * per_layer
    mac += d * cfg.head_hidden + cfg.head_hidden * num_dofs if cfg.head_hidden else d * num_dofs
    return 2.0 * mac


def predict(net: PoseTransformer, pose_aa: np.ndarray, *, batch: int = 8192) -> np.ndarray:
    """Batched inference (T, 63) -> (T, N) float64 under ``torch.inference_mode``."""
    net.eval()
    x = torch.as_tensor(np.asarray(pose_aa, dtype=np.float32).reshape(-1, NUM_BODY_POSE_JOINTS * 3))
    out = []
    with torch.inference_mode():
        for s in range(0, x.shape[0], batch):
            out.append(net(x[s:s + batch]))
    if not out:
        return np.zeros((0, net.num_dofs))
    return torch.cat(out).double().numpy()


def finite_limits(joint_limits: np.ndarray, default_span: float = math.pi) -> np.ndarray:
    """Replace unbounded limits (±inf, or lo >= hi) with ±default_span [rad] so squashing is defined."""
    lim = np.array(joint_limits, dtype=np.float64, copy=True)
    bad = ~np.isfinite(lim) | (lim[:, 1:2] <= lim[:, 0:1])
    lim[:, 0] = np.where(bad[:, 0], -default_span, lim[:, 0])
    lim[:, 1] = np.where(bad[:, 1], default_span, lim[:, 1])
    return lim
