"""PoseTransformer: one frame of SMPL+H body pose -> robot joint angles, inside the joint limits by construction.

Architecture after upstream GBC (upstream-gbc-facts §14.1): per-joint features (B, J, C) are mixed along the joint
axis by a linear J -> V layer into V "virtual-joint" tokens of width C, embedded C -> d_model with a learnable
positional embedding, run through a post-norm Transformer encoder, mean-pooled, and projected to N outputs. Two
departures, both for accuracy per FLOP on one CPU core: the per-joint features are the axis-angle *plus* the 9
rotation-matrix entries (the matrix is a smooth function of the pose, the axis-angle is not near π), and the output
is squashed into the joint limits, ``q = lo + (hi - lo) · sigmoid(z)``, so it can never leave them.

The default size (8 tokens, d_model 32, 1 head, 2 layers, feed-forward 64, FK features; ~0.3 MFLOP/frame) was
chosen by measurement on one core (``torch.set_num_threads(1)``, batch 8192, busy 2-core machine): 16 tokens ran at
~19,700 frames/s, 8 tokens at ~32,800 frames/s, 8 tokens with d_model 48 at ~22,800 frames/s; the upstream size
(256 tokens, d 64, 4 layers, ff 2048: 0.64 GFLOP/frame) cannot reach 20,000. One attention head instead of four
costs ~40 % of the attention time at 8 tokens (PyTorch's CPU kernel handles many tiny heads poorly) for the same
accuracy once the Gauss-Newton step (:mod:`gbc_mj.retarget.polish`) has run. ``torch.jit.trace`` did not help on
CPU (±10 %). Figures: validation/reports/bench_retarget.md, validation/reports/train_g1.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from gbc_mj.smpl_joints import BODY_PARENTS

NUM_BODY_POSE_JOINTS = 21  # SMPL body joints 1..21 (the root is not an input)


@dataclass(frozen=True)
class NetConfig:
    """Size of the PoseTransformer. Defaults measured on one CPU core (see module docstring)."""

    num_tokens: int = 8  # virtual-joint tokens (upstream 256); 8 keeps attention cheap on one core
    d_model: int = 32  # token width (upstream 64)
    # one head: 2.6x cheaper attention on one core than 4 at 8 tokens (validation/reports/train_g1.md)
    num_heads: int = 1
    num_layers: int = 2  # upstream 4
    dim_ff: int = 64  # upstream 2048 (PyTorch default), which dominates upstream's FLOPs
    dropout: float = 0.0  # no dropout: the model is small and trained on dense augmented data
    # per-joint token features: "aa" = upstream's 3 axis-angle numbers; "aa+rotmat" adds the 9 local matrix entries;
    # "fk" adds the joint's global position and orientation from a built-in human FK on the fitted, scaled skeleton
    # (3 + 9 more): the network then maps target points to angles (like IK) instead of composing rotation chains
    # itself, which generalises far better to poses outside the training clips (measured on CMU BVH).
    features: str = "fk"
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
    # K² = a aᵀ − θ² I for the skew matrix K of a: no batched 3x3 matmul
    return a[..., None] * k + b[..., None] * (aa[..., :, None] * aa[..., None, :]) + (1.0 - b * theta2)[..., None] * eye


class PoseTransformer(nn.Module):
    """(B, 21·3) body axis-angle -> (B, N) joint angles in [lo, hi].

    Args:
        joint_limits: (N, 2) [rad] lower/upper limits (finite).
        cfg: network size.
        init_pose: (N,) the initial output for any input (clamped into the limits), so training starts from the
            robot's default posture instead of mid-range.
        skeleton_rest: (22, 3) rest joints [m] of the fitted human skeleton, SMPL frame, already multiplied by the
            fit scale (features "fk" only; zeros are fine when a state dict is loaded afterwards).
    """

    def __init__(self, joint_limits: np.ndarray, cfg: NetConfig = NetConfig(),
                 init_pose: np.ndarray | None = None, skeleton_rest: np.ndarray | None = None) -> None:
        super().__init__()
        lim = np.array(joint_limits, dtype=np.float64)
        if lim.ndim != 2 or lim.shape[1] != 2 or not np.isfinite(lim).all() or (lim[:, 1] <= lim[:, 0]).any():
            raise ValueError(f"joint_limits must be finite (N, 2) with lo < hi, got shape {lim.shape}")
        self.cfg = cfg
        n = lim.shape[0]
        self.num_dofs = n
        self.register_buffer("lo", torch.as_tensor(lim[:, 0], dtype=torch.float32))
        self.register_buffer("span", torch.as_tensor(lim[:, 1] - lim[:, 0], dtype=torch.float32))
        self.register_buffer("hi", torch.as_tensor(lim[:, 1], dtype=torch.float32))
        self.limits = lim.copy()  # float64 copy: predict() clips to it, so float32 rounding cannot leave the box
        if cfg.features not in FEATURE_WIDTH:
            raise ValueError(f"NetConfig.features must be one of {sorted(FEATURE_WIDTH)}, got {cfg.features!r}")
        c = FEATURE_WIDTH[cfg.features]
        self.in_feat = c
        self.fk_features = cfg.features in ("fk", "fk_global")
        if self.fk_features:
            rest = np.zeros((22, 3)) if skeleton_rest is None else np.asarray(skeleton_rest, np.float64)
            par = np.asarray(BODY_PARENTS)
            off = rest.copy()
            off[1:] = rest[1:] - rest[par[1:]]
            off[0] = 0.0
            self.register_buffer("rest_offsets", torch.as_tensor(off, dtype=torch.float32))
            rc = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # R_c: SMPL -> robot axes
            self.register_buffer("root_rot", torch.as_tensor(rc, dtype=torch.float32))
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
        if self.cfg.features == "aa":
            return aa
        local = axis_angle_to_mat(aa)
        if not self.fk_features:
            return torch.cat((aa, local.flatten(-2)), dim=-1)
        pos, rot = _human_fk_torch(local, self.rest_offsets, self.root_rot)
        if self.cfg.features == "fk_global":
            return torch.cat((pos, rot.flatten(-2)), dim=-1)
        return torch.cat((aa, local.flatten(-2), pos, rot.flatten(-2)), dim=-1)

    def logits(self, pose_aa: torch.Tensor) -> torch.Tensor:
        f = self.features(pose_aa)  # (B, J, C)
        tok = self.joint_mix(f.transpose(1, 2)).transpose(1, 2)  # (B, V, C)
        h = self.embed(tok) + self.pos_emb
        h = self.encoder(h)
        return self.head(h.mean(dim=1))

    def forward(self, pose_aa: torch.Tensor) -> torch.Tensor:
        """(B, 63) body axis-angle [rad] -> (B, N) joint angles [rad], strictly inside the limits."""
        q = self.lo + self.span * torch.sigmoid(self.logits(pose_aa))
        return torch.minimum(torch.maximum(q, self.lo), self.hi)  # float32 rounding of lo + span at the ends


FEATURE_WIDTH = {"aa": 3, "aa+rotmat": 12, "fk": 24, "fk_global": 12}


def _human_fk_torch(local: torch.Tensor, offsets: torch.Tensor, root_rot: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Root-relative FK of joints 1..21: local rotations (B, 21, 3, 3), rest bone vectors (22, 3), root (3, 3).

    Returns positions (B, 21, 3) relative to the pelvis and global rotations (B, 21, 3, 3), robot base axes
    (pelvis orientation = ``root_rot``).
    """
    b = local.shape[0]
    rots: list[torch.Tensor] = [root_rot.expand(b, 3, 3)]
    poss: list[torch.Tensor] = [torch.zeros(b, 3, dtype=local.dtype, device=local.device)]
    # one joint at a time (parents precede children): 21 plain bmm's cost less than per-level stacking/indexing
    for j in range(1, 22):
        p = BODY_PARENTS[j]
        pr = rots[p]
        poss.append(poss[p] + pr @ offsets[j])
        rots.append(torch.bmm(pr, local[:, j - 1]))
    return torch.stack(poss[1:], dim=1), torch.stack(rots[1:], dim=1)


def flops_per_frame(cfg: NetConfig, num_dofs: int) -> float:
    """Approximate multiply-adds ×2 per frame (for the benchmark report)."""
    v, d, f, c = cfg.num_tokens, cfg.d_model, cfg.dim_ff, FEATURE_WIDTH[cfg.features]
    mac = NUM_BODY_POSE_JOINTS * v * c + v * c * d
    per_layer = v * (4 * d * d + 2 * d * f) + 2 * v * v * d
    mac += cfg.num_layers * per_layer
    mac += d * cfg.head_hidden + cfg.head_hidden * num_dofs if cfg.head_hidden else d * num_dofs
    return 2.0 * mac


def _encoder_layer_eval(h: torch.Tensor, layer: nn.TransformerEncoderLayer) -> torch.Tensor:
    """One ``nn.TransformerEncoderLayer`` in eval mode (no dropout), written out with functional ops.

    Same maths as the layer (packed in-projection, scaled dot-product attention per head, residuals, layer norms,
    feed-forward), to float32 round-off; ~20 % cheaper on one core than PyTorch's fused fast path for this model's
    tiny shapes (8 tokens, d_model 32), which spends most of its time in per-sample attention bookkeeping.
    """
    b, v, d = h.shape
    att = layer.self_attn
    nh = att.num_heads
    hd = d // nh

    def sa(x: torch.Tensor) -> torch.Tensor:
        qkv = F.linear(x, att.in_proj_weight, att.in_proj_bias).view(b, v, 3, nh, hd)
        q, k, vv = (t.transpose(1, 2) for t in qkv.unbind(2))  # (B, H, V, hd)
        a = F.scaled_dot_product_attention(q, k, vv).transpose(1, 2).reshape(b, v, d)
        return F.linear(a, att.out_proj.weight, att.out_proj.bias)

    def ff(x: torch.Tensor) -> torch.Tensor:
        return F.linear(layer.activation(F.linear(x, layer.linear1.weight, layer.linear1.bias)),
                        layer.linear2.weight, layer.linear2.bias)

    n1, n2 = layer.norm1, layer.norm2
    if layer.norm_first:
        h = h + sa(F.layer_norm(h, n1.normalized_shape, n1.weight, n1.bias, n1.eps))
        return h + ff(F.layer_norm(h, n2.normalized_shape, n2.weight, n2.bias, n2.eps))
    h = F.layer_norm(h + sa(h), n1.normalized_shape, n1.weight, n1.bias, n1.eps)
    return F.layer_norm(h + ff(h), n2.normalized_shape, n2.weight, n2.bias, n2.eps)


def _forward_eval(net: PoseTransformer, pose_aa: torch.Tensor) -> torch.Tensor:
    """``net(pose_aa)`` in eval mode with the encoder layers written out (:func:`_encoder_layer_eval`)."""
    enc = net.encoder
    if getattr(enc, "norm", None) is not None or not all(
            isinstance(layer, nn.TransformerEncoderLayer) and layer.self_attn.batch_first
            and layer.self_attn._qkv_same_embed_dim and layer.self_attn.in_proj_bias is not None
            for layer in enc.layers):
        return net(pose_aa)
    f = net.features(pose_aa)  # (B, J, C)
    tok = net.joint_mix(f.transpose(1, 2)).transpose(1, 2)  # (B, V, C)
    h = net.embed(tok) + net.pos_emb
    for layer in enc.layers:
        h = _encoder_layer_eval(h, layer)
    q = net.lo + net.span * torch.sigmoid(net.head(h.mean(dim=1)))
    return torch.minimum(torch.maximum(q, net.lo), net.hi)


def predict(net: PoseTransformer, pose_aa: np.ndarray, *, batch: int = 2048) -> np.ndarray:
    """Batched inference (T, 63) -> (T, N) float64 under ``torch.inference_mode``.

    Batches of 2048 frames keep the activations in cache: ~42k frames/s on one core vs ~36k at 8192.
    """
    net.eval()
    x = torch.as_tensor(np.array(pose_aa, dtype=np.float32).reshape(-1, NUM_BODY_POSE_JOINTS * 3))
    out = []
    with torch.inference_mode():
        for s in range(0, x.shape[0], batch):
            out.append(_forward_eval(net, x[s:s + batch]))
    if not out:
        return np.zeros((0, net.num_dofs))
    q = torch.cat(out).double().numpy()
    return np.clip(q, net.limits[:, 0], net.limits[:, 1])


def finite_limits(joint_limits: np.ndarray, default_span: float = math.pi) -> np.ndarray:
    """Replace unbounded limits (±inf, or lo >= hi) with ±default_span [rad] so squashing is defined."""
    lim = np.array(joint_limits, dtype=np.float64, copy=True)
    bad = ~np.isfinite(lim) | (lim[:, 1:2] <= lim[:, 0:1])
    lim[:, 0] = np.where(bad[:, 0], -default_span, lim[:, 0])
    lim[:, 1] = np.where(bad[:, 1], default_span, lim[:, 1])
    return lim
