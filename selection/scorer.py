"""The learned trajectory scorer: predicts a plan's PDMS sub-scores from the scene and the plan,
and composes them into a meta-score with PDMS's structure (`spec` section RQ3 of the paper).

A scene encoder (any `policies` backbone) gives tokens; an MLP embeds the plan's waypoints, plus
an MLP of the plan-scene interaction features (clearances to the extrapolated agents, distances
to lanes, kinematics: `selection.interaction`) and of the PDM metrics of the plan against a
constant-velocity forecast of the observed agents (`selection.forecast`), into a query; attention from the
query to the scene tokens gives a plan-conditioned feature; one head
per sub-score: BCE for the binary / ternary ones (NC, DAC, DDC, TTC, C; soft targets in
{0, 0.5, 1}), regression for EP. Meta-score: PDMS's own aggregation (`scoring.metric_table.aggregate`,
NC x DAC x (5 EP + 5 TTC + 2 C) / 12) of the predicted probabilities.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from navplan.core.atomic import atomic_path, write_json
from navplan.policies.backbones import make_backbone
from navplan.policies.diffusion import normalize_trajectory
from navplan.scoring.metric_table import aggregate, metric_names
from navplan.selection.forecast import FORECAST_FEATURES, forecast_features
from navplan.selection.interaction import FEATURES, interaction_features

REGRESSION = ("EP",)
BINARY = tuple(name for name in metric_names("v1") if name not in REGRESSION)
HEADS = BINARY + REGRESSION


@dataclass(frozen=True)
class ScorerConfig:
    backbone: str = "vector_small"
    """Scene encoder: a `policies.backbones` name."""
    backbone_kwargs: dict = field(default_factory=dict)
    width: int = 128
    heads: int = 4
    interaction: bool = True
    """Add the plan-scene interaction features (`selection.interaction`) to each plan's query."""
    forecast: bool = True
    """Add the PDM metrics of each plan against a constant-velocity forecast of the observed agents
    (`selection.forecast`). They need each scene's map and route, so a scorer with them needs the
    scenes (`requires_scene`), as HybridDrive and DualDrive over it then do."""
    forecast_model: str = "constant_velocity"
    """How those features forecast the observed agents: PDM-Closed's constant velocity, or
    `constant_acceleration` from the speed change their history shows (`selection.forecast`)."""


RANK_SHARPNESS = 10.0  # the meta-score is a fraction: a 0.1 gap in it is a logit of 1


def pairwise_rank_loss(meta: torch.Tensor, truth: torch.Tensor, tie: float = 1e-6) -> torch.Tensor:
    """RankNet's logistic loss over the candidate pairs of each scene whose true PDMS differ (meta and
    truth [B, C]): low when the meta-score orders them as the truth does; 0 where no pair differs."""
    dm = meta[:, :, None] - meta[:, None, :]
    better = (truth[:, :, None] - truth[:, None, :]) > tie  # [B, C, C]: i truly beats j
    if not better.any():
        return meta.sum() * 0.0
    return F.softplus(-RANK_SHARPNESS * dm[better]).mean()


def meta_score(parts: dict[str, torch.Tensor]) -> torch.Tensor:
    """PDMS's structure on predicted sub-scores: multipliers times the weighted mean."""
    return aggregate(parts, "v1")


class TrajectoryScorer(nn.Module):
    def __init__(self, config: ScorerConfig = ScorerConfig()):
        super().__init__()
        self.config = config
        self.encoder = make_backbone(config.backbone, **config.backbone_kwargs)
        w = config.width
        self.project = nn.Linear(self.encoder.dim, w)
        self.plan_embed = nn.Sequential(nn.Linear(24, w), nn.GELU(), nn.Linear(w, w))
        if config.interaction:
            self.interaction_embed = nn.Sequential(nn.Linear(FEATURES, 2 * w), nn.GELU(), nn.Linear(2 * w, w))
        if config.forecast:
            self.forecast_embed = nn.Sequential(nn.Linear(len(FORECAST_FEATURES), w), nn.GELU(), nn.Linear(w, w))
        self.attend = nn.MultiheadAttention(w, config.heads, batch_first=True)
        self.trunk = nn.Sequential(nn.LayerNorm(2 * w), nn.Linear(2 * w, w), nn.GELU())
        self.heads = nn.ModuleDict({name: nn.Linear(w, 1) for name in HEADS})

    @property
    def requires_scene(self) -> bool:
        return self.config.forecast

    def forward(
        self, obs: dict[str, torch.Tensor], plans: torch.Tensor, forecast: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """obs [B, ...], plans [B, C, 8, 3] (metres), forecast [B, C, 6] (`forecast_features`, when
        the config uses them) -> logits / values [B, C] per sub-score."""
        tokens = self.project(self.encoder(obs))  # [B, L, w]
        query = self.plan_embed(normalize_trajectory(plans).flatten(2))  # [B, C, w]
        if self.config.interaction:
            query = query + self.interaction_embed(interaction_features(obs, plans))
        if self.config.forecast:
            if forecast is None:
                raise ValueError("this scorer reads forecast features (ScorerConfig.forecast): pass forecast [B, C, 6]")
            query = query + self.forecast_embed(forecast)
        attended, _ = self.attend(query, tokens, tokens)
        feature = self.trunk(torch.cat([query, attended], dim=-1))
        return {name: head(feature).squeeze(-1) for name, head in self.heads.items()}

    def predict(
        self, obs: dict[str, torch.Tensor], plans: torch.Tensor, forecast: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Predicted sub-scores in [0, 1] and the meta-score, [B, C] each."""
        raw = self(obs, plans, forecast)
        parts = {name: torch.sigmoid(raw[name]) for name in HEADS}
        parts["meta"] = meta_score(parts)
        return parts

    def loss(
        self,
        obs: dict[str, torch.Tensor],
        plans: torch.Tensor,
        targets: dict[str, torch.Tensor],
        forecast: torch.Tensor | None = None,
        pairwise: float = 0.0,
    ) -> torch.Tensor:
        """The heads' fit to the true sub-scores; with `pairwise` > 0 also that weight times the within-scene
        ranking loss of the meta-score (`pairwise_rank_loss`): what a selector needs is the order."""
        raw = self(obs, plans, forecast)
        bce = sum(F.binary_cross_entropy_with_logits(raw[n], targets[n]) for n in BINARY)
        mse = sum(F.mse_loss(torch.sigmoid(raw[n]), targets[n]) for n in REGRESSION)
        loss = bce + 5.0 * mse
        if pairwise > 0:
            meta = meta_score({n: torch.sigmoid(raw[n]) for n in HEADS})
            loss = loss + pairwise * pairwise_rank_loss(meta, aggregate(targets, "v1"))
        return loss

    @torch.no_grad()
    def score(
        self,
        obs_batch: dict[str, np.ndarray],
        plans: np.ndarray,
        scenes: Sequence | None = None,
        forecast: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """numpy in, numpy out: plans [B, C, 8, 3] -> sub-scores and `meta` [B, C]. A scorer with
        forecast features needs each observation's scene (or `ScoringCache`), or the features."""
        self.eval()
        if self.config.forecast and forecast is None:
            if scenes is None:
                raise ValueError(
                    "this scorer reads forecast features (ScorerConfig.forecast): pass the scenes of the observations"
                )
            forecast = forecast_features(obs_batch, scenes, plans, self.config.forecast_model)
        obs = {k: torch.as_tensor(np.asarray(v), dtype=torch.float32) for k, v in obs_batch.items()}
        extra = None if forecast is None or not self.config.forecast else torch.as_tensor(forecast, dtype=torch.float32)
        out = self.predict(obs, torch.as_tensor(np.asarray(plans), dtype=torch.float32), extra)
        return {k: v.numpy().astype(np.float64) for k, v in out.items()}

    def save(self, folder: str | Path) -> Path:
        from safetensors.torch import save_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / "scorer.safetensors", suffix=".safetensors") as tmp:
            save_file({k: v.contiguous() for k, v in self.state_dict().items()}, str(tmp))
        write_json(folder / "config.json", dataclasses.asdict(self.config))
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> TrajectoryScorer:
        from safetensors.torch import load_file

        folder = Path(folder)
        if not (folder / "config.json").exists():
            raise FileNotFoundError(f"{folder / 'config.json'} is missing: not a saved TrajectoryScorer")
        fields = json.loads((folder / "config.json").read_text())
        fields.setdefault("interaction", False)  # scorers saved before the interaction features
        fields.setdefault("forecast", False)  # ... and before the forecast features
        scorer = cls(ScorerConfig(**fields))
        scorer.load_state_dict(load_file(str(folder / "scorer.safetensors")))
        return scorer
