"""Backbone pretraining on a scene-understanding task, the same budget for every branch.

The paper's branches start from pretrained backbones (public image pretraining; a VLM adapted to
driving). Here each backbone first learns to forecast the agents it is shown: from its tokens, a
small cross-attention probe queried with each agent's current position predicts where that agent
is 1, 2 and 3 s later (the scene's own logs; never the human's plan). Doing so needs what a
planner needs — who moves where, read from the history channels or vectors — and nothing it would
not see. Only the backbone's weights are kept; the probe is thrown away. Equal steps, batch and
seed for every branch make the stage fair.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tensordict import TensorDict
from torch import nn
from tqdm import tqdm

from navplan.core.atomic import atomic_path, write_json
from navplan.core.config_checks import check_positive
from navplan.core.fingerprint import output_lock, read_fingerprint
from navplan.data.geometry import absolute_to_relative
from navplan.data.scene_source import source_fingerprint
from navplan.envs.observation import ObservationConfig, observed_agents
from navplan.envs.scene_cache import scene_cache
from navplan.policies.backbones import BACKBONE_NAMES, make_backbone
from navplan.policies.backbones.base import Backbone
from navplan.policies.branches import BRANCHES, OBSERVATION
from navplan.rl.run_log import RunLog, claim_run, run_fingerprint
from navplan.rl.training import lr_at
from navplan.sources.catalog import open_source

FORECAST_KEYFRAMES = (2, 4, 6)  # agent keyframes 1, 2 and 3 s ahead
WEIGHTS = "backbone.safetensors"


@dataclass(frozen=True)
class PretrainConfig:
    branch: str = "fast"
    """Whose backbone to pretrain: a demo branch name."""
    backbone: str | None = None
    """Another `policies.backbones` name instead of the branch's (a control planner's, e.g. "vit")."""
    backbone_kwargs: dict = field(default_factory=dict)
    """Keyword arguments of that backbone."""
    observation: dict = field(default_factory=lambda: dict(OBSERVATION))
    """The env's observation config (as IL's)."""
    scenes: str = "synthetic-train"
    """Scenes to learn from (IL's training split: pretraining sees no other data)."""
    train_limit: int | None = None
    steps: int = 300
    batch_size: int = 64
    lr: float = 1e-3
    min_lr: float = 1e-5
    warmup_steps: int = 30
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    seed: int = 0
    threads: int = 2
    out: str = "results/pretrain/fast"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.branch not in BRANCHES:
            raise ValueError(f"PretrainConfig.branch must be one of {sorted(BRANCHES)}, got {self.branch!r}")
        if self.backbone is None and self.backbone_kwargs:
            raise ValueError(
                "PretrainConfig.backbone_kwargs needs PretrainConfig.backbone (the branch's own has its own)"
            )
        if self.backbone is not None and self.backbone not in BACKBONE_NAMES:
            raise ValueError(f"PretrainConfig.backbone must be one of {list(BACKBONE_NAMES)}, got {self.backbone!r}")
        check_positive(self, integers=("steps", "batch_size", "threads"), numbers=("lr",), optional=("train_limit",))


class ForecastProbe(nn.Module):
    """Per agent: a query from its current position attends over the backbone's tokens and
    regresses its displacement at each forecast keyframe."""

    def __init__(self, dim: int, heads: int = 4):
        super().__init__()
        self.query = nn.Sequential(nn.Linear(2, dim), nn.GELU(), nn.Linear(dim, dim))
        self.attend = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.out = nn.Sequential(
            nn.LayerNorm(dim), nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, 2 * len(FORECAST_KEYFRAMES))
        )

    def forward(self, tokens: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        query = self.query(positions / 50.0)
        attended, _ = self.attend(query, tokens, tokens, need_weights=False)
        return self.out(attended + query).unflatten(-1, (len(FORECAST_KEYFRAMES), 2))


def forecast_targets(scene, config: ObservationConfig) -> tuple[np.ndarray, np.ndarray]:
    """Displacements [N, K, 2] (ego frame, metres, from each shown agent's position now) and their
    mask [N, K], in the observation's agent order."""
    targets = np.zeros((config.max_agents, len(FORECAST_KEYFRAMES), 2))
    mask = np.zeros((config.max_agents, len(FORECAST_KEYFRAMES)))
    chosen = observed_agents(scene, config)
    keys = [k for k in FORECAST_KEYFRAMES if k < len(scene.agent_times)]
    if len(chosen) and keys:
        now = absolute_to_relative(scene.ego[:3], scene.agent_poses[chosen, 0])[:, :2]
        later = absolute_to_relative(scene.ego[:3], scene.agent_poses[chosen][:, keys])[..., :2]
        valid = scene.agent_valid[chosen][:, keys] & scene.agent_valid[chosen, :1]
        targets[: len(chosen), : len(keys)] = (later - now[:, None]) * valid[..., None]
        mask[: len(chosen), : len(keys)] = valid
    return targets, mask


def forecast_data(config: PretrainConfig) -> TensorDict:
    cache = scene_cache(config.scenes, config.observation, config.train_limit)
    observation_config = ObservationConfig(**config.observation)
    rows, targets, masks = [], [], []
    for i in tqdm(range(len(cache)), desc="pretraining data", disable=not config.progress):
        entry = cache.get(i)
        target, mask = forecast_targets(entry.cache.scene, observation_config)
        rows.append(entry.observation)
        targets.append(target)
        masks.append(mask)
    data = {key: torch.as_tensor(np.stack([r[key] for r in rows]), dtype=torch.float32) for key in rows[0]}
    data["forecast"] = torch.as_tensor(np.stack(targets), dtype=torch.float32)
    data["forecast_mask"] = torch.as_tensor(np.stack(masks), dtype=torch.float32)
    return TensorDict(data, batch_size=[len(rows)])


def forecast_loss(backbone: Backbone, probe: ForecastProbe, batch: TensorDict) -> torch.Tensor:
    """Masked mean squared displacement error, in units of 10 m."""
    obs = {key: batch[key] for key in batch.keys() if key not in ("forecast", "forecast_mask")}
    predicted = probe(backbone(obs), obs["agents"][..., :2])
    error = ((predicted - batch["forecast"] / 10.0) ** 2).sum(-1) * batch["forecast_mask"]
    return error.sum() / batch["forecast_mask"].sum().clamp(min=1.0)


def pretrained_backbone(config: PretrainConfig) -> tuple[str, dict]:
    """The backbone a run trains: the branch's, unless `backbone` names another."""
    if config.backbone is not None:
        return config.backbone, dict(config.backbone_kwargs)
    spec = BRANCHES[config.branch]
    return spec.backbone, dict(spec.backbone_kwargs)


def pretrain_fingerprint(config: PretrainConfig) -> dict:
    """The run's fingerprint; a branch's own backbone leaves the override fields out, so runs made
    before they existed still match."""
    fingerprint = run_fingerprint(config, scenes=source_fingerprint(open_source(config.scenes, config.train_limit)))
    if config.backbone is None and not config.backbone_kwargs:
        for key in ("backbone", "backbone_kwargs"):
            fingerprint["inputs"]["config"].pop(key)
    return fingerprint


def pretrain_backbone(config: PretrainConfig, overwrite: bool = False) -> dict:
    """Train the branch's backbone on the forecasting task and write its weights to
    `out/backbone.safetensors` (atomically) with a summary; a finished run is returned as is."""
    with output_lock(config.out):
        out = Path(config.out)
        claim_run(out, pretrain_fingerprint(config), overwrite)
        if (out / "summary.json").exists() and (out / WEIGHTS).exists() and not overwrite:
            import json

            return json.loads((out / "summary.json").read_text())
        torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)
        name, kwargs = pretrained_backbone(config)
        backbone = make_backbone(name, **kwargs)
        probe = ForecastProbe(backbone.dim)
        parameters = [*backbone.parameters(), *probe.parameters()]
        optimizer = torch.optim.AdamW(parameters, lr=config.lr, weight_decay=config.weight_decay)
        data = forecast_data(config)
        write_json(out / "config.json", dataclasses.asdict(config))
        log = RunLog(out, resume_step=0)
        n, started = data.batch_size[0], time.time()
        per_epoch = max(1, n // config.batch_size)
        first = last = None
        for step in tqdm(range(config.steps), desc=f"pretrain {config.branch}", disable=not config.progress):
            epoch, within = divmod(step, per_epoch)
            order = np.random.default_rng([config.seed, epoch]).permutation(n)
            batch = data[torch.as_tensor(order[within * config.batch_size : (within + 1) * config.batch_size])]
            for group in optimizer.param_groups:
                group["lr"] = lr_at(step, config)
            backbone.train()
            loss = forecast_loss(backbone, probe, batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(parameters, config.grad_clip)
            optimizer.step()
            last = loss.item()
            first = last if first is None else first
            log.log(step + 1, {"loss_forecast": last, "lr": lr_at(step, config)})
        log.close()
        state = {k: v.detach().contiguous() for k, v in backbone.state_dict().items()}
        with atomic_path(out / WEIGHTS, suffix=".safetensors") as tmp:
            save_file(state, str(tmp))
        summary = {
            "backbone": name,
            "backbone_kwargs": kwargs,
            "steps": config.steps,
            "first_loss": first,
            "final_loss": last,
            "wall_s": time.time() - started,
            "fingerprint": read_fingerprint(out),
        }
        return write_json(out / "summary.json", summary)


def load_pretrained(backbone: Backbone, folder: str | Path, backbone_name: str, backbone_kwargs: dict) -> Backbone:
    """Load a pretraining run's weights into `backbone`; refuses another backbone's run by name."""
    import json

    folder = Path(folder)
    summary_path = folder / "summary.json"
    if not summary_path.exists() or not (folder / WEIGHTS).exists():
        raise FileNotFoundError(f"{folder}: not a finished pretraining run (needs summary.json and {WEIGHTS})")
    summary = json.loads(summary_path.read_text())
    recorded = (summary.get("backbone"), summary.get("backbone_kwargs", {}))
    if recorded != (backbone_name, dict(backbone_kwargs)):
        raise ValueError(
            f"{summary_path}: pretrained backbone {recorded[0]!r} {recorded[1]}, but the planner's is "
            f"{backbone_name!r} {dict(backbone_kwargs)}"
        )
    backbone.load_state_dict(load_file(str(folder / WEIGHTS)))
    return backbone
