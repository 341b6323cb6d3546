"""The paper's selection table on the demo branches: single branches, oracles, trajectory mean,
scorer on endpoints only, HybridDrive and DualDrive (gamma chosen on validation), on synthetic-test,
with the scorer trained on synthetic-train only. Writes `{"rows": [{"method", "PDMS", ...}]}`."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from envs.atomic import atomic_path
from envs.scoring.scorer import score_many
from policies.branches import OBSERVATION
from policies.planner import DiffusionPlanner
from rl.data import scene_cache
from selection.candidates import interpolate
from selection.scorer import HEADS
from selection.train_scorer import (
    ScorerTrainConfig,
    perturbed_pair,
    scorer_quality,
    train_scorer,
)

MAX_SLOW_SHARE = 0.3


def _split(cache, fast: DiffusionPlanner, slow: DiffusionPlanner, batch: int = 64) -> dict:
    """Observations and both branches' deterministic plans for every scene of a split."""
    entries = [cache.get(i) for i in range(len(cache))]
    obs = {k: np.stack([e.observation[k] for e in entries]) for k in entries[0].observation}
    plans = {}
    for name, planner in (("fast", fast), ("slow", slow)):
        start = time.perf_counter()
        plans[name] = np.concatenate([planner.plan({k: v[i:i + batch] for k, v in obs.items()}) for i in range(0, len(entries), batch)])
        plans[f"{name}_ms"] = 1000 * (time.perf_counter() - start) / len(entries)
    return {"entries": entries, "obs": obs, **plans}


def _true(entries, candidates: np.ndarray) -> dict[str, np.ndarray]:
    results = score_many([(e.cache, c) for e, c in zip(entries, candidates)], "v1")
    return {name: np.stack([getattr(r, name) for r in results]) for name in (*HEADS, "PDMS")}


def run_selection(fast_dir: str, slow_dir: str, out: str = "results/selection.json", seed: int = 0, train_limit: int | None = None,
                  scorer_epochs: int = 10, threads: int = 2, eval_limit: int | None = None) -> dict:
    torch.set_num_threads(threads)
    fast, slow = DiffusionPlanner.load(fast_dir), DiffusionPlanner.load(slow_dir)
    splits = {name: _split(scene_cache(f"synthetic-{name}", OBSERVATION, train_limit if name == "train" else eval_limit), fast, slow)
              for name in ("train", "val", "test")}
    rng = np.random.default_rng(seed)
    for split in splits.values():
        split["candidates"] = interpolate(split["fast"], split["slow"])  # [N, 11, 8, 3]: fast first, slow last
        split["truth"] = _true(split["entries"], split["candidates"])
    train = splits["train"]
    extra = perturbed_pair(train["fast"], train["slow"], 6, rng)
    plans = np.concatenate([train["candidates"], extra], axis=1)
    extra_truth = _true(train["entries"], extra)
    data = {"obs": train["obs"], "plans": plans, "labels": {n: np.concatenate([train["truth"][n], extra_truth[n]], axis=1) for n in HEADS}}
    scorer = train_scorer(data, ScorerTrainConfig(epochs=scorer_epochs, seed=seed, out=str(Path(out).parent / "scorer"), progress=False,
                                                  threads=threads))
    for split in splits.values():
        split["meta"] = scorer.score(split["obs"], split["candidates"])["meta"]
    val, test = splits["val"], splits["test"]
    quality = scorer_quality(scorer, {"obs": test["obs"], "plans": test["candidates"], "labels": {n: test["truth"][n] for n in HEADS}})

    def pdms_of(split, choice):
        return float(split["truth"]["PDMS"][np.arange(len(choice)), choice].mean())

    def dual_choice(split, gamma):
        fast_ok = split["meta"][:, 0] >= gamma
        hybrid = np.argmax(split["meta"], axis=1)
        return np.where(fast_ok, 0, hybrid), ~fast_ok

    gammas = np.quantile(val["meta"][:, 0], np.linspace(0.0, 0.5, 26))
    feasible = [(pdms_of(val, dual_choice(val, g)[0]), -g, g) for g in gammas if dual_choice(val, g)[1].mean() <= MAX_SLOW_SHARE]
    gamma = max(feasible)[2]
    n = len(test["entries"])
    endpoints = np.where(test["meta"][:, 0] >= test["meta"][:, -1], 0, 10)
    dual, slow_calls = dual_choice(test, gamma)
    truth = test["truth"]["PDMS"]
    rows = [
        {"method": "fast", "PDMS": pdms_of(test, np.zeros(n, int))},
        {"method": "slow", "PDMS": pdms_of(test, np.full(n, 10))},
        {"method": "oracle_best_of_2", "PDMS": float(np.maximum(truth[:, 0], truth[:, 10]).mean())},
        {"method": "oracle_best_of_11", "PDMS": float(truth.max(axis=1).mean())},
        {"method": "trajectory_mean", "PDMS": pdms_of(test, np.full(n, 5))},
        {"method": "scorer_endpoints_only", "PDMS": pdms_of(test, endpoints)},
        {"method": "hybriddrive", "PDMS": pdms_of(test, np.argmax(test["meta"], axis=1))},
        {"method": "dualdrive", "PDMS": pdms_of(test, dual), "gamma": float(gamma), "slow_share": float(slow_calls.mean()),
         "mean_ms": float(test["fast_ms"] + slow_calls.mean() * test["slow_ms"])},
    ]
    better = max(rows[0]["PDMS"], rows[1]["PDMS"])
    gap = rows[2]["PDMS"] - better
    result = {"rows": rows, "seed": seed, "scenes": n, "scorer_quality": quality,
              "hybrid_recovers_oracle_gap": (rows[6]["PDMS"] - better) / gap if gap > 0 else float("nan"),
              "latency_ms": {"fast": test["fast_ms"], "slow": test["slow_ms"], "hybrid": test["fast_ms"] + test["slow_ms"]}}
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(result, indent=1))
    return result
