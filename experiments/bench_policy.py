"""Planner latency for `make bench`: every backbone x head preset at batch 1 and 64, one thread,
after warm-up, the median over scenes (batch 1) or over batches (batch 64, per scene)."""

from __future__ import annotations

import tempfile
import time

import gymnasium as gym
import numpy as np
import torch

import navplan.envs  # noqa: F401
from navplan.core.feature_cache import write_features
from navplan.policies.base import stack_observations
from navplan.policies.branches import BRANCHES, make_branch
from navplan.policies.dit import PRESETS
from navplan.policies.planner import DiffusionPlanner, PlannerConfig

CACHED_TOKENS, CACHED_DIM = 256, 1536  # a VLM-like cached sequence (InternVL3-2B width)


def _observations(count: int, features_path: str) -> list[dict]:
    env = gym.make(
        "NavsimPlan-v0",
        config={
            "scene_limit": count,
            "scene_order": "cycle",
            "observation": {"bev": True, "features_path": features_path},
        },
    ).unwrapped
    return [env.reset()[0] for _ in range(count)]


def _median_ms(planner, batches: list[dict], per: int) -> float:
    planner.plan(batches[0])
    times = []
    for batch in batches:
        start = time.perf_counter()
        planner.plan(batch)
        times.append((time.perf_counter() - start) * 1000 / per)
    return float(np.median(times))


def plan_latency_rows(scenes: int = 16, big_batch: int = 64, repeats: int = 3) -> list[dict]:
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        path = f"{folder}/features.npz"
        tokens = [f"synthetic-train-{i:05d}" for i in range(max(scenes, big_batch))]
        write_features(
            path,
            tokens,
            np.random.default_rng(0).normal(size=(len(tokens), CACHED_TOKENS, CACHED_DIM)).astype(np.float32),
        )
        obs = _observations(max(scenes, big_batch), path)
    singles = [stack_observations([o]) for o in obs[:scenes]]
    big = [stack_observations(obs[:big_batch])] * repeats
    configs = {
        name: PlannerConfig(backbone=b, backbone_kwargs={"dim": CACHED_DIM} if b == "cached" else {}, name=name)
        for name, b in (
            ("resnet", "resnet"),
            ("vit", "vit"),
            ("vector_small", "vector_small"),
            ("vector_large", "vector_large"),
            ("cached", "cached"),
        )
    }
    for preset in sorted(PRESETS):
        for name, config in list(configs.items()) + [(b, BRANCHES[b]) for b in ("fast", "slow")]:
            planner = (
                make_branch(name, head=preset)
                if name in BRANCHES
                else DiffusionPlanner(PlannerConfig(**{**config.__dict__, "head": preset}))
            )
            planner.eval()
            for batch, data, per in ((1, singles, 1), (big_batch, big, big_batch)):
                rows.append(
                    {
                        "bench": "plan_latency",
                        "policy": name,
                        "head": preset,
                        "batch": batch,
                        "ms_per_scene": round(_median_ms(planner, data, per), 2),
                    }
                )
    return rows
