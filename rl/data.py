"""Demonstrations and evaluation as TensorDicts: scene observations (the env's own builder) with
the logged human plan as the target, from any scene source."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from tqdm import tqdm

from navplan.envs.observation import OBSERVATION_KEYS
from navplan.envs.scene_cache import SceneCache
from navplan.policies.base import stack_observations
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.training import stream_seed
from navplan.scoring.metric_table import ALL_SCORES
from navplan.scoring.scorer import score, score_many

SCORE_NAMES = tuple(name for name in ALL_SCORES if name != "EC")
"""The scores a planner's evaluation averages (EC needs the previous frame's plan: `evaluate_extended_comfort`)."""


def demonstrations(cache: SceneCache, progress: bool = True) -> TensorDict:
    """[S] TensorDict: every observation key, `target` [8, 3] (the human plan), `scene_index`."""
    rows, targets, indices = [], [], []
    for i in tqdm(range(len(cache)), desc="demonstrations", disable=not progress):
        entry = cache.get(i)
        future = entry.cache.scene.human_future
        if future is None or len(future) < 8:
            continue
        rows.append(entry.observation)
        targets.append(future[:8])
        indices.append(i)
    if not rows:
        raise ValueError("no scene with a logged human future to imitate")
    data = {key: torch.as_tensor(np.stack([r[key] for r in rows]), dtype=torch.float32) for key in rows[0]}
    data["target"] = torch.as_tensor(np.stack(targets), dtype=torch.float32)
    data["scene_index"] = torch.as_tensor(indices, dtype=torch.int64)
    return TensorDict(data, batch_size=[len(rows)])


MODEL_INPUTS = OBSERVATION_KEYS + ("backbone_tokens",)  # what a planner reads from a TensorDict


def observation_of(td: TensorDict) -> dict[str, torch.Tensor]:
    """The planner inputs of a TensorDict (observation keys and cached backbone tokens)."""
    keys = set(td.keys())
    return {key: td[key] for key in MODEL_INPUTS if key in keys}


@torch.no_grad()
def planner_plans(
    planner: DiffusionPlanner,
    cache: SceneCache,
    batch_size: int = 64,
    eta: float = 0.0,
    seed: int = 0,
    tokens: np.ndarray | None = None,
) -> np.ndarray:
    """[S, 8, 3] the planner's plans for every scene of `cache`: deterministic (eta = 0), or
    ReCogDrive's stochastic sampling (eta = 1), seeded per batch from (seed, batch start).
    `tokens` [S, L, d] (`backbone_tokens_of`) stand in for the backbone: planners that share a
    backbone's weights plan from one forward of it."""
    planner.eval()
    plans = []
    for start, obs in observation_batches(cache, batch_size):
        if tokens is not None:
            obs["backbone_tokens"] = tokens[start : start + batch_size]
        plans.append(planner.plan(obs, eta=eta, seed=None if eta == 0 else stream_seed(seed, "train_noise", start)))
    return np.concatenate(plans)


def backbone_tokens_of(planner: DiffusionPlanner, cache: SceneCache, batch_size: int = 64) -> np.ndarray:
    """[S, L, d] the planner's backbone tokens for every scene of `cache`, in `planner_plans`' batches."""
    return np.concatenate(
        [
            planner.backbone_tokens(planner.tensors(obs), batch_size).numpy()
            for _, obs in observation_batches(cache, batch_size)
        ]
    )


def observation_batches(cache: SceneCache, batch_size: int):
    """(start, stacked observations) per batch of `cache`'s scenes, in order: one batch in memory
    at a time (a split's BEV rasters together would not fit)."""
    for start in range(0, len(cache), batch_size):
        yield (
            start,
            stack_observations([cache.get(i).observation for i in range(start, min(start + batch_size, len(cache)))]),
        )


def mean_scores(cache: SceneCache, plans: np.ndarray, version: str = "v1", batch_size: int = 64) -> dict[str, float]:
    """Mean sub-scores of one plan [S, 8, 3] per scene of `cache` (NaN where a score is NaN everywhere)."""
    totals: dict[str, list] = {}
    for start in range(0, len(cache), batch_size):
        entries = [cache.get(i) for i in range(start, min(start + batch_size, len(cache)))]
        chunk = plans[start : start + len(entries)]
        for result in score_many([(e.cache, p[None]) for e, p in zip(entries, chunk, strict=True)], version):
            for name in SCORE_NAMES:
                totals.setdefault(name, []).append(float(getattr(result, name)[0]))
    return {
        name: float(np.nanmean(values)) if not np.all(np.isnan(values)) else float("nan")
        for name, values in totals.items()
    }


def evaluate_planner(
    planner: DiffusionPlanner,
    cache: SceneCache,
    version: str = "v1",
    batch_size: int = 64,
    eta: float = 0.0,
    seed: int = 0,
) -> dict[str, float]:
    """Mean sub-scores of the planner's plans over every scene of `cache`: deterministic (eta = 0),
    or ReCogDrive's stochastic evaluation (eta = 1, std floor 1e-4, noise clipped to 1), seeded."""
    return mean_scores(cache, planner_plans(planner, cache, batch_size, eta, seed), version, batch_size)


@torch.no_grad()
def evaluate_extended_comfort(planner: DiffusionPlanner, cache: SceneCache, batch_size: int = 64) -> dict[str, float]:
    """Mean v2 EC of the planner's deterministic plans on the scenes of `cache` whose previous frame
    (0.5 s before) is in `cache` too, and how many there were. EC compares a
    frame's plan with the plan made one frame before, so only a source of consecutive frames (the
    Argoverse 2 or OpenScene logs) measures it; a source without any raises."""
    planner.eval()
    plans = []
    for start in range(0, len(cache), batch_size):
        obs = stack_observations([cache.get(i).observation for i in range(start, min(start + batch_size, len(cache)))])
        plans.extend(planner.plan(obs))
    index = {cache.source.token(i): i for i in range(len(cache))}
    ec = []
    for i in range(len(cache)):
        entry = cache.get(i)
        before = index.get(entry.cache.scene.previous_token)
        if before is None or entry.cache.scene.previous_ego is None:
            continue
        ec.append(float(score(entry.cache, plans[i][None], "v2", previous_plans=plans[before][None]).EC[0]))
    if not ec:
        raise ValueError(
            f"no scene of {cache.source.name!r} has its previous frame in the source, so EC cannot be measured"
        )
    return {"EC": float(np.mean(ec)), "windows": len(ec)}
