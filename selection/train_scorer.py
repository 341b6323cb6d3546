"""Training data and training for the learned trajectory scorer, on `synthetic-train` only:
plans of the branches, their interpolations and random perturbations, labelled by the PDM scorer
in one batched call per scene, with their forecast features (`selection.forecast`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from navplan.core.atomic import write_json
from navplan.envs.scene_cache import SceneCache
from navplan.policies.base import Policy, stack_observations
from navplan.policies.checkpoint import save_checkpoint
from navplan.scoring.metric_table import aggregate
from navplan.scoring.scorer import score_many
from navplan.selection.forecast import forecast_features
from navplan.selection.hybrid import branch_plans, hybrid_candidates
from navplan.selection.scorer import HEADS, ScorerConfig, TrajectoryScorer


def perturb(plans: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """[B, 8, 3] -> [B, count, 8, 3]: speed scaled (0.6-1.4x) and a lateral drift growing with time."""
    b = len(plans)
    t = (np.arange(1, 9) / 8.0)[None, None, :]
    scale = rng.uniform(0.6, 1.4, (b, count, 1))
    lateral = rng.normal(0.0, 1.5, (b, count, 1)) * t**2
    out = np.repeat(plans[:, None], count, axis=1)
    out[..., 0] = plans[:, None, :, 0] * scale
    out[..., 1] = plans[:, None, :, 1] + lateral
    out[..., 2] = plans[:, None, :, 2] + np.arctan(2 * lateral / np.maximum(out[..., 0], 1.0)) * 0.5
    return out


def perturbed_pair(first: np.ndarray, last: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """[B, count, 8, 3]: half the perturbations around the first branch's plans, half around the last's."""
    return np.concatenate([perturb(first, count // 2, rng), perturb(last, count - count // 2, rng)], axis=1)


def candidate_set(
    branches: Sequence[Policy], obs: dict, scenes, rng: np.random.Generator, perturbations: int
) -> np.ndarray:
    """HybridDrive's candidates of the branches plus perturbations: the scorer's training plans."""
    plans = branch_plans(branches, obs, scenes)
    return np.concatenate([hybrid_candidates(plans), perturbed_pair(plans[0], plans[-1], perturbations, rng)], axis=1)


def build_dataset(
    branches: Sequence[Policy],
    cache: SceneCache,
    perturbations: int = 6,
    seed: int = 0,
    batch: int = 64,
    progress: bool = True,
    forecast_model: str = "constant_velocity",
) -> dict:
    """obs (numpy, [S, ...]), plans [S, C, 8, 3], labels {sub-score: [S, C]} from the true scorer,
    forecast [S, C, 6] (the scorer's forecast features, `forecast_model` as the scorer's config says)."""
    rng = np.random.default_rng(seed)
    obs_rows, plan_rows, forecast_rows, labels = [], [], [], {name: [] for name in HEADS}
    for start in tqdm(range(0, len(cache), batch), desc="scorer data", disable=not progress):
        entries = [cache.get(i) for i in range(start, min(start + batch, len(cache)))]
        obs = stack_observations([e.observation for e in entries])
        scenes = [e.cache.scene for e in entries]
        candidates = candidate_set(branches, obs, scenes, rng, perturbations)
        results = score_many([(e.cache, c) for e, c in zip(entries, candidates, strict=False)], "v1")
        obs_rows.append(obs)
        plan_rows.append(candidates)
        forecast_rows.append(forecast_features(obs, [e.cache for e in entries], candidates, forecast_model))
        for name in HEADS:
            labels[name].append(np.stack([getattr(r, name) for r in results]))
    return {
        "obs": {k: np.concatenate([o[k] for o in obs_rows]) for k in obs_rows[0]},
        "plans": np.concatenate(plan_rows),
        "forecast": np.concatenate(forecast_rows),
        "labels": {k: np.concatenate(v) for k, v in labels.items()},
    }


@dataclass(frozen=True)
class ScorerTrainConfig:
    epochs: int = 20
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    threads: int = 2
    out: str = "results/scorer"
    progress: bool = True
    pairwise_weight: float = 0.0
    """Weight of the within-scene ranking loss of the meta-score beside the heads' fit (0: heads only)."""


def train_scorer(
    data: dict, config: ScorerTrainConfig = ScorerTrainConfig(), scorer_config: ScorerConfig = ScorerConfig()
) -> TrajectoryScorer:
    """Fit the scorer's heads to the true sub-scores of `data` (`build_dataset`), saving a checkpoint
    each epoch and the scorer to `config.out`; data order and weights follow `config.seed`."""
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    scorer = TrajectoryScorer(scorer_config)
    optimizer = torch.optim.AdamW(scorer.parameters(), lr=config.lr, weight_decay=1e-4)
    obs = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in data["obs"].items()}
    plans = torch.as_tensor(data["plans"], dtype=torch.float32)
    labels = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in data["labels"].items()}
    if scorer_config.forecast and "forecast" not in data:
        raise ValueError(
            "the scorer reads forecast features (ScorerConfig.forecast) but the data has no 'forecast' [S, C, 6]"
        )
    forecast = torch.as_tensor(data["forecast"], dtype=torch.float32) if scorer_config.forecast else None
    n = len(plans)
    steps = 0
    for epoch in tqdm(range(config.epochs), desc="scorer", disable=not config.progress):
        order = torch.as_tensor(np.random.default_rng([config.seed, epoch]).permutation(n))
        scorer.train()
        for i in range(0, n, config.batch_size):
            idx = order[i : i + config.batch_size]
            loss = scorer.loss(
                {k: v[idx] for k, v in obs.items()},
                plans[idx],
                {k: v[idx] for k, v in labels.items()},
                None if forecast is None else forecast[idx],
                pairwise=config.pairwise_weight,
            )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(scorer.parameters(), 1.0)
            optimizer.step()
            steps += 1
        save_checkpoint(Path(config.out) / "checkpoint.pt", {"model": scorer.state_dict(), "epoch": epoch + 1})
    scorer.save(config.out)
    write_json(
        Path(config.out) / "train.json", {"config": dataclasses.asdict(config), "steps": steps, "samples": int(n)}
    )
    return scorer


def scorer_quality(scorer: TrajectoryScorer, data: dict) -> dict:
    """Per sub-score: ROC AUC of the binary heads (where both classes occur), MAE of EP, and the
    rank correlation of the meta-score with the true PDMS."""
    from scipy.stats import spearmanr
    from sklearn.metrics import roc_auc_score

    predicted = scorer.score(data["obs"], data["plans"], forecast=data.get("forecast"))
    out = {}
    for name in HEADS:
        truth, guess = data["labels"][name].ravel(), predicted[name].ravel()
        if name == "EP":
            out["EP_mae"] = float(np.mean(np.abs(truth - guess)))
        elif len(np.unique(truth >= 0.75)) == 2:
            out[f"{name}_auc"] = float(roc_auc_score(truth >= 0.75, guess))
    labels = data["labels"]
    pdms = aggregate(labels, "v1")
    out["meta_spearman"] = float(spearmanr(pdms.ravel(), predicted["meta"].ravel()).statistic)
    return out
