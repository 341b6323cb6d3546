"""The ReCogDrive DiT planner head ("LightningDiT", ReCogDrive, arXiv:2506.08052).

Waypoint tokens = Linear(3 w -> w)[history embedding, mean-pooled backbone tokens, noisy-action
embedding] + a learned position embedding; AdaLN-zero conditioning from timestep + ego status;
blocks alternate self-attention over the 8 waypoints (even) and cross-attention to the backbone
tokens (odd); RMSNorm pre-norms, QK-norm, RoPE on the waypoint queries (and keys in
self-attention), SwiGLU FFN; a final AdaLN layer to the 512-wide decision feature; an MLP action
head predicting epsilon.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from navplan.data.constants import PLAN_POSES
from navplan.policies.diffusion import (
    comfort_scaled_plans,
    denormalize_trajectory,
    normalize_trajectory,
    scale_positions,
)


@dataclass(frozen=True)
class DiTConfig:
    """Sizes of the head. `paper` is ReCogDrive's small preset; `cpu` trains on a laptop."""

    width: int = 384
    """Token width (8 heads x 48 in the paper)."""
    depth: int = 16
    """Blocks (even: self-attention, odd: cross-attention)."""
    heads: int = 8
    decision_dim: int = 512
    """The decision feature: the per-waypoint output before the action head."""
    mlp_hidden: int = 1024
    """Hidden width of the history / status encoders and of the action head."""
    timestep_dim: int = 256
    """Sinusoidal width of the conditioning timestep (diffusers Timesteps(256))."""
    train_steps: int = 100
    inference_steps: int = 5
    speed_scale: bool = False
    """A learnt common scale s = exp(log_s) of the plan's positions (headings kept; `scale_positions`),
    applied to the last denoising step's mean (log_s = 0: the plan as denoised). Not in ReCogDrive's
    head and untouched by IL (its loss never runs the chain); RL can learn it (`RLConfig.speed_scale_lr`,
    `speed_scale_std`)."""
    speed_decel_limit: float = 0.0
    """With `speed_scale`: 0 scales every position by s (braking at once); > 0 drives the same path at
    s times its pace with the change eased in at most this many m/s² (`comfort_scaled_plans`), so a
    slowdown does not push a braking plan past the comfort bounds v2's HC checks."""

    def __post_init__(self):
        if self.width % self.heads or (self.width // self.heads) % 2:
            raise ValueError(f"width {self.width} must split into {self.heads} heads of even size")


PRESETS = {
    "paper": DiTConfig(),
    "cpu": DiTConfig(width=128, depth=4, heads=4, mlp_hidden=256),
}


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal embedding [B, dim] of (float) timesteps [B] (cos first, as diffusers flips to)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]
    # computed in float32 whatever the head's dtype
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1).to(t.dtype)


class Mlp(nn.Module):
    """timm's Mlp with a norm layer: fc1 -> GELU -> LayerNorm -> fc2."""

    def __init__(self, d_in: int, hidden: int, d_out: int):
        super().__init__()
        self.fc1, self.norm, self.fc2 = nn.Linear(d_in, hidden), nn.LayerNorm(hidden), nn.Linear(hidden, d_out)

    def forward(self, x):
        return self.fc2(self.norm(F.gelu(self.fc1(x))))


def rope_tables(positions: int, head_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """cos / sin [positions, head_dim / 2] of rotary position embedding (base 10000)."""
    inv = 1.0 / (10000 ** (torch.arange(0, head_dim, 2, dtype=torch.float32) / head_dim))
    angles = torch.arange(positions, dtype=torch.float32)[:, None] * inv[None]
    return angles.cos(), angles.sin()


def rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate pairs of channels of [B, H, S, D] by their position's angle."""
    x1, x2 = x[..., 0::2], x[..., 1::2]
    return torch.stack([x1 * cos - x2 * sin, x1 * sin + x2 * cos], dim=-1).flatten(-2)


class Attention(nn.Module):
    """Multi-head attention with QK RMSNorm; RoPE on queries (and keys when attending to itself).
    Query, key and value projections are one fused Linear (the same parameters as three)."""

    def __init__(self, width: int, heads: int, cross: bool):
        super().__init__()
        self.heads, self.cross = heads, cross
        head_dim = width // heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)
        self.q_norm, self.k_norm = nn.RMSNorm(head_dim, eps=1e-6), nn.RMSNorm(head_dim, eps=1e-6)
        cos, sin = rope_tables(PLAN_POSES, head_dim)
        self.register_buffer("rope_cos", cos, persistent=False)
        self.register_buffer("rope_sin", sin, persistent=False)

    def forward(self, x, context=None):
        b, s, w = x.shape
        h = self.heads
        kv = self.kv(context if self.cross else x)
        q = self.q_norm(self.q(x).view(b, s, h, w // h).transpose(1, 2))
        k, v = kv.view(b, kv.shape[1], 2, h, w // h).permute(2, 0, 3, 1, 4)
        k = self.k_norm(k)
        cos, sin = self.rope_cos[:s], self.rope_sin[:s]
        q = rope(q, cos, sin)
        if not self.cross:
            k = rope(k, cos, sin)
        y = F.scaled_dot_product_attention(q, k, v)
        return self.out(y.transpose(1, 2).reshape(b, s, w))


class SwiGLU(nn.Module):
    def __init__(self, width: int, hidden: int):
        super().__init__()
        self.w1, self.w2, self.w3 = nn.Linear(width, hidden), nn.Linear(width, hidden), nn.Linear(hidden, width)

    def forward(self, x):
        return self.w3(F.silu(self.w1(x)) * self.w2(x))


def modulate(x, shift, scale):
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    def __init__(self, width: int, heads: int, cross: bool):
        super().__init__()
        self.cross = cross
        self.norm1, self.norm2 = nn.RMSNorm(width, eps=1e-6), nn.RMSNorm(width, eps=1e-6)
        self.attn = Attention(width, heads, cross)
        self.ffn = SwiGLU(width, width)
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 6 * width))
        nn.init.zeros_(self.modulation[1].weight)
        nn.init.zeros_(self.modulation[1].bias)

    def forward(self, x, cond, context):
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(cond).chunk(6, dim=-1)
        x = x + gate1[:, None] * self.attn(modulate(self.norm1(x), shift1, scale1), context)
        return x + gate2[:, None] * self.ffn(modulate(self.norm2(x), shift2, scale2))


class DiTHead(nn.Module):
    """epsilon(x_t, t | backbone tokens, ego status, history) and the decision feature."""

    def __init__(self, config: DiTConfig, backbone_dim: int):
        super().__init__()
        w = config.width
        self.config = config
        self.projector = nn.Linear(backbone_dim, w)
        self.history_encoder = Mlp(3 * 4, config.mlp_hidden, w)
        self.status_encoder = Mlp(8, config.mlp_hidden, w)
        self.action_in = nn.Linear(3, w)
        self.action_mix = nn.Sequential(nn.Linear(2 * w, w), nn.SiLU(), nn.Linear(w, w))
        self.position = nn.Parameter(torch.randn(PLAN_POSES, w) * 0.02)
        self.fusion = nn.Linear(3 * w, w)
        self.time_mlp = nn.Sequential(nn.Linear(config.timestep_dim, w), nn.SiLU(), nn.Linear(w, w))
        self.blocks = nn.ModuleList(DiTBlock(w, config.heads, cross=bool(i % 2)) for i in range(config.depth))
        self.final_norm = nn.RMSNorm(w, eps=1e-6)
        self.final_modulation = nn.Sequential(nn.SiLU(), nn.Linear(w, 2 * w))
        nn.init.zeros_(self.final_modulation[1].weight)
        nn.init.zeros_(self.final_modulation[1].bias)
        self.final_linear = nn.Linear(w, config.decision_dim)
        self.action_head = Mlp(config.decision_dim, config.mlp_hidden, 3)
        self.speed_log_scale = nn.Parameter(torch.zeros(())) if config.speed_scale else None

    def scale_speed(
        self, x: torch.Tensor, cond: dict[str, torch.Tensor], log_offset: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The last step's mean x [B, 8, 3] (normalised) driven at the learnt speed scale: positions
        scaled (`scale_positions`; exactly x when the head has none or it is 1) or, with a
        `speed_decel_limit`, the pace eased (`comfort_scaled_plans`, from `cond["ego_speed"]`);
        `log_offset` [B] moves each plan's log-scale (RL's exploration of the scale)."""
        if self.speed_log_scale is None:
            if log_offset is not None:
                raise ValueError("a speed-scale offset needs a head with a speed scale (DiTConfig.speed_scale)")
            return x
        log_scale = self.speed_log_scale if log_offset is None else self.speed_log_scale + log_offset
        return drive_at(x, log_scale.exp(), cond["ego_speed"], self.config.speed_decel_limit)

    def condition(self, tokens: torch.Tensor, status: torch.Tensor, history: torch.Tensor) -> dict[str, torch.Tensor]:
        """What stays fixed along a denoising chain: projected tokens [B, L, w], their mean, the
        history embedding and the status embedding."""
        context = self.projector(tokens)
        return {
            "context": context,
            "pooled": context.mean(dim=1),
            "history": self.history_encoder(history),
            "status": self.status_encoder(status),
        }

    def forward(
        self, x_t: torch.Tensor, t: torch.Tensor, cond: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """x_t [B, 8, 3] normalised, t [B] -> (epsilon [B, 8, 3], decision feature [B, 8, 512])."""
        w = self.config.width
        b = x_t.shape[0]
        action = self.action_in(x_t)
        action = self.action_mix(
            torch.cat([action, timestep_embedding(t, w)[:, None].expand(b, PLAN_POSES, w)], dim=-1)
        )
        action = action + self.position[None]
        tokens = self.fusion(
            torch.cat(
                [
                    cond["history"][:, None].expand(b, PLAN_POSES, w),
                    cond["pooled"][:, None].expand(b, PLAN_POSES, w),
                    action,
                ],
                dim=-1,
            )
        )
        c = self.time_mlp(timestep_embedding(t, self.config.timestep_dim)) + cond["status"]
        for block in self.blocks:
            tokens = block(tokens, c, cond["context"])
        shift, scale = self.final_modulation(c).chunk(2, dim=-1)
        decision = self.final_linear(modulate(self.final_norm(tokens), shift, scale))
        return self.action_head(decision), decision


def drive_at(x: torch.Tensor, scale: torch.Tensor | float, ego_speed: torch.Tensor, decel_limit: float) -> torch.Tensor:
    """Normalised plans x [B, 8, 3] at `scale` (a number or one per plan [B]) times their speed:
    every position scaled (decel_limit 0) or the pace eased within `decel_limit` m/s² of the ego's
    speed [B] and of the plan's own."""
    if decel_limit <= 0:
        return scale_positions(x, scale[:, None, None] if torch.is_tensor(scale) and scale.dim() == 1 else scale)
    return normalize_trajectory(comfort_scaled_plans(denormalize_trajectory(x), scale, ego_speed, decel_limit))


def config_dict(config: DiTConfig) -> dict:
    return asdict(config)
