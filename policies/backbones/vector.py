"""The scene-vector transformer: one token per agent (now and its 2 s history), per map polyline, for the ego (status +
history) and for the route, encoded with a transformer that ignores padded entries. Its token
sequence stands in for a VLM's hidden states in the demo's slow branch."""

from __future__ import annotations

import torch
from torch import nn

from navplan.data.constants import AGENT_HISTORY_TIMES
from navplan.policies.backbones.base import Backbone

HISTORY_FEATURES = len(AGENT_HISTORY_TIMES) * 5  # x, y, cos h, sin h and the mask per past keyframe
SIZES = {"small": {"dim": 128, "depth": 2, "heads": 4}, "large": {"dim": 384, "depth": 12, "heads": 8}}


def _mlp(d_in: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_out), nn.GELU(), nn.LayerNorm(d_out), nn.Linear(d_out, d_out))


class SceneVectorBackbone(Backbone):
    input_keys = (
        "agents",
        "agents_mask",
        "agents_history",
        "agents_history_mask",
        "map_polylines",
        "map_attributes",
        "map_mask",
        "ego_status",
        "ego_history",
        "route",
    )

    def __init__(
        self,
        size: str = "small",
        agent_features: int = 15,
        polyline_points: int = 20,
        route_points: int = 20,
        dim: int | None = None,
        depth: int | None = None,
        heads: int | None = None,
    ):
        super().__init__()
        if size not in SIZES:
            raise ValueError(f"size must be one of {sorted(SIZES)}, got {size!r}")
        spec = SIZES[size]
        self.dim = dim or spec["dim"]
        self.agent = _mlp(agent_features + HISTORY_FEATURES, self.dim)
        self.polyline = _mlp(polyline_points * 2 + 4, self.dim)
        self.ego = _mlp(8 + 4 * 5, self.dim)
        self.route = _mlp(route_points * 3, self.dim)
        self.kind = nn.Parameter(torch.randn(4, self.dim) * 0.02)  # ego, route, agent, polyline
        layer = nn.TransformerEncoderLayer(
            self.dim,
            heads or spec["heads"],
            4 * self.dim,
            dropout=0.0,
            batch_first=True,
            norm_first=True,
            activation="gelu",
        )
        self.encoder = nn.TransformerEncoder(layer, depth or spec["depth"], enable_nested_tensor=False)
        self.norm = nn.LayerNorm(self.dim)

    def forward(self, obs):
        b = obs["ego_status"].shape[0]
        ego = self.ego(torch.cat([obs["ego_status"], obs["ego_history"].flatten(1)], dim=-1))[:, None] + self.kind[0]
        route = self.route(obs["route"].flatten(1))[:, None] + self.kind[1]
        history = torch.cat([obs["agents_history"].flatten(2), obs["agents_history_mask"]], dim=-1)
        agents = self.agent(torch.cat([obs["agents"], history], dim=-1)) + self.kind[2]
        polylines = (
            self.polyline(torch.cat([obs["map_polylines"].flatten(2), obs["map_attributes"]], dim=-1)) + self.kind[3]
        )
        tokens = torch.cat([ego, route, agents, polylines], dim=1)
        keep = torch.cat(
            [torch.ones(b, 2, dtype=torch.bool, device=tokens.device), obs["agents_mask"] > 0.5, obs["map_mask"] > 0.5],
            dim=1,
        )
        out = self.encoder(tokens, src_key_padding_mask=~keep)
        return self.norm(out) * keep[..., None]  # padded tokens carry zeros
