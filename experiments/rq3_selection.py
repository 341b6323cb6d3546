"""The paper's RQ3 table on the demo branches, on synthetic-test, with the scorer trained on
synthetic-train and gamma chosen on synthetic-val only:

- each single branch; within-model Best-of-n (the deterministic plan plus n - 1 stochastic DDIM
  samples, eta = 1, the true scorer picks) for n = 3, 6; cross-model oracle Best-of-2 (both
  deterministic plans) and Best-of-6 (three of each), Best-of-11 over HybridDrive's candidates;
- trajectory mean (alpha = 0.5); rule-based selection (`rule_based_choice`); PDM-Closed's rule on the
  11 candidates (`forecast_rule_choice`: the best PDMS against the constant-velocity forecast); adaptive weighting
  (a gradient-boosting model of the oracle's best alpha, fitted on train); the scorer on the two
  endpoints only; HybridDrive; DualDrive (gamma: the best val PDMS with at most 30 % slow calls);
- control planners (`controls`, e.g. the ViT of `backbone_controls`): single planners the wrappers
  must beat too. The single planner chosen on val is the best of the branches and the controls, and
  `paired` holds each wrapper against it, against every single planner, and against the
  endpoints-only scorer, by paired bootstrap over scenes.

Latencies are per scene at batch 1 on one thread after a warm-up, medians over scenes: DualDrive's
mean latency is fast + scorer(1 plan) + slow share x (slow + scorer(11 plans)); HybridDrive's is
fast + slow + scorer(11). Tail risk: scenes where a selector's plan scores more than 0.2 / 0.5
below the Best-of-11 oracle (no fallback). `run_study` repeats the table over seeds of the
branches and reports mean and spread (sample standard deviation).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from navplan.core.atomic import write_json
from navplan.core.object_spec import SpecError
from navplan.data.synthetic import split_size
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.cli.commands import Command, pairs, positive_int, print_json, run_command
from navplan.evaluation.paired import gap_closed_if_any, paired_bootstrap, seed_spread
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.training import stream_seed
from navplan.scoring.cache import proposal_scores
from navplan.scoring.scorer import score_many
from navplan.selection.candidates import candidate_alphas, interpolate
from navplan.selection.forecast import FORECAST_FEATURES, PROGRESS_SCALE, forecast_features
from navplan.selection.interaction import interaction_features_numpy
from navplan.selection.scorer import HEADS, ScorerConfig, TrajectoryScorer
from navplan.selection.train_scorer import (
    ScorerTrainConfig,
    perturbed_pair,
    scorer_quality,
    train_scorer,
)

TABLE_VERSION = 4  # bump when a row is added or redefined: finished seeds of another version are rerun
MAX_SLOW_SHARE = 0.3
SAMPLES = 5  # stochastic plans per branch besides the deterministic one: Best-of-n for n <= 6
LATENCY_SCENES = 24
TAIL_GAPS = (0.2, 0.5)


def _plans(planner: DiffusionPlanner, obs: dict, seed: int, batch: int = 64) -> np.ndarray:
    """[N, 1 + SAMPLES, 8, 3]: the deterministic plan, then seeded eta = 1 samples."""
    out = []
    for i in range(0, len(obs["ego_status"]), batch):
        chunk = {k: v[i : i + batch] for k, v in obs.items()}
        out.append(
            planner.plan_samples(
                chunk, [None] + [stream_seed(seed, "train_noise", 7919 * k + i) for k in range(1, SAMPLES + 1)]
            )
        )
    return np.concatenate(out)


def _split(cache, fast: DiffusionPlanner, slow: DiffusionPlanner, seed: int, samples: bool) -> dict:
    """Observations and both branches' deterministic plans for every scene of a split (and their
    stochastic samples where `samples`: only the test split's Best-of-n rows need them)."""
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    if samples:
        drawn = {name: _plans(planner, obs, seed) for name, planner in (("fast", fast), ("slow", slow))}
        return {
            "entries": entries,
            "obs": obs,
            "fast": drawn["fast"][:, 0],
            "slow": drawn["slow"][:, 0],
            "samples": drawn,
        }
    plans = {name: planner.plan_in_batches(obs) for name, planner in (("fast", fast), ("slow", slow))}
    return {"entries": entries, "obs": obs, **plans}


def _true(entries, candidates: np.ndarray) -> dict[str, np.ndarray]:
    results = score_many([(e.cache, c) for e, c in zip(entries, candidates, strict=False)], "v1")
    return {name: np.stack([getattr(r, name) for r in results]) for name in (*HEADS, "PDMS")}


def control_pdms(planner: DiffusionPlanner, val: dict, test: dict) -> dict[str, np.ndarray]:
    """A control planner's per-scene PDMS on val and test (its deterministic plans)."""
    return {
        name: _true(split["entries"], planner.plan_in_batches(split["obs"])[:, None])["PDMS"][:, 0]
        for name, split in (("val", val), ("test", test))
    }


def _features(obs: dict, plans: np.ndarray) -> np.ndarray:
    return interaction_features_numpy(obs, plans)


def rule_based_choice(obs: dict, endpoints: np.ndarray) -> np.ndarray:
    """Index 0 (fast) or 1 (slow) per scene by a hand-made rule on the observation: prefer a plan that
    keeps a positive clearance to every constant-velocity agent ahead (now and 1 s ahead of itself)
    and stays within 2.5 m of a lane centreline; between equals, the one reaching further along the
    route; ties go to the fast plan."""
    features = _features(obs, endpoints)  # [N, 2, F]
    per_pose = features[..., :64].reshape(*features.shape[:2], 8, 8)
    safe = (per_pose[..., 0].min(-1) > 0) & (per_pose[..., 3].min(-1) > 0)
    on_lane = per_pose[..., 5].max(-1) * 10 < 2.5
    progress = features[..., 64]
    rank = 2.0 * safe + 1.0 * on_lane + 0.01 * np.tanh(progress)
    return np.where(rank[:, 1] > rank[:, 0], 1, 0)


def forecast_rule_choice(forecast: np.ndarray) -> np.ndarray:
    """Candidate index per scene by PDM-Closed's own rule: the best PDMS against the
    constant-velocity forecast (`selection.forecast` features [N, C, 6]), progress normalised
    within the scene's candidates; nothing learned."""
    names = dict(zip(FORECAST_FEATURES, np.moveaxis(forecast, -1, 0), strict=False))
    names["raw_progress"] = names.pop("progress") * PROGRESS_SCALE
    return np.array(
        [int(np.argmax(proposal_scores({k: v[i] for k, v in names.items()}, "v1"))) for i in range(len(forecast))]
    )


def _adaptive_alpha(train: dict, test: dict, seed: int) -> np.ndarray:
    """Candidate index per test scene from a regression of the oracle's best alpha on the endpoints'
    interaction features [fast; slow; fast - slow] (fitted on train)."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    alphas = candidate_alphas()

    def inputs(split):
        f = _features(split["obs"], split["candidates"][:, [0, -1]])
        return np.concatenate([f[:, 0], f[:, 1], f[:, 0] - f[:, 1]], axis=1)

    truth = train["truth"]["PDMS"]
    best = truth >= truth.max(axis=1, keepdims=True) - 1e-9
    target = (best * alphas).sum(1) / best.sum(1)  # the mean alpha of the tied best candidates
    model = HistGradientBoostingRegressor(max_iter=200, random_state=seed).fit(inputs(train), target)
    return np.abs(model.predict(inputs(test))[:, None] - alphas[None]).argmin(axis=1)


def candidate_diagnostics(truth: np.ndarray, meta: np.ndarray, alphas: np.ndarray, tie: float = 1e-9) -> dict:
    """Why interpolated candidates help or not, from each scene's true PDMS and the scorer's
    meta-score of every candidate ([N, C], endpoints first and last):

    - headroom: how often, and by how much, an interior candidate truly beats both endpoints (the
      most the interpolations can add over a perfect choice between the two plans);
    - calibration per candidate: mean predicted against mean true PDMS and the mean absolute error;
    - ranking AUC within scenes: of the candidate pairs whose true PDMS differ, the share the scorer
      orders rightly (ties in the score count half), over all pairs, the endpoint pair only, and the
      pairs of an interior candidate with an endpoint;
    - what the scorer did: how often it picked an interior candidate, and the true PDMS of those picks
      against its own endpoint pick on the same scenes."""
    truth, meta = np.asarray(truth, dtype=np.float64), np.asarray(meta, dtype=np.float64)
    if truth.shape != meta.shape or truth.ndim != 2 or truth.shape[1] != len(alphas) or truth.shape[1] < 3:
        raise ValueError(f"truth {truth.shape} and meta {meta.shape} must both be [scenes, {len(alphas)}]")
    n, c = truth.shape
    interior, ends = truth[:, 1:-1].max(1), np.maximum(truth[:, 0], truth[:, -1])
    beats = interior > ends + tie

    i, j = np.triu_indices(c, k=1)
    true_diff, meta_diff = truth[:, i] - truth[:, j], meta[:, i] - meta[:, j]
    counted = np.abs(true_diff) > tie
    agree = np.where(np.abs(meta_diff) > 0, (np.sign(meta_diff) == np.sign(true_diff)).astype(float), 0.5)

    def auc(pairs: np.ndarray) -> dict:
        mask = counted & pairs[None]
        return {"auc": float(agree[mask].mean()) if mask.any() else None, "pairs": int(mask.sum())}

    endpoint_pair = (i == 0) & (j == c - 1)
    interior_endpoint = ((i == 0) | (j == c - 1)) & ~endpoint_pair
    picked = meta.argmax(1)
    endpoint_pick = np.where(meta[:, 0] >= meta[:, -1], 0, c - 1)
    rows = np.arange(n)
    took_interior = (picked > 0) & (picked < c - 1)
    return {
        "scenes": n,
        "headroom": {
            "interior_beats_both_endpoints_share": float(beats.mean()),
            "mean_gain_where_it_does": float((interior - ends)[beats].mean()) if beats.any() else 0.0,
            "oracle_of_all_minus_oracle_of_endpoints": float(truth.max(1).mean() - ends.mean()),
        },
        "per_candidate": [
            {
                "alpha": float(a),
                "true_pdms": float(truth[:, k].mean()),
                "predicted": float(meta[:, k].mean()),
                "mae": float(np.abs(meta[:, k] - truth[:, k]).mean()),
                "picked_share": float((picked == k).mean()),
                "truly_best_share": float((truth[:, k] >= truth.max(1) - tie).mean()),
            }
            for k, a in enumerate(alphas)
        ],
        "ranking_auc": {
            "all_pairs": auc(np.ones_like(i, dtype=bool)),
            "endpoint_pair": auc(endpoint_pair),
            "interior_with_endpoint": auc(interior_endpoint),
        },
        "scorer_picks": {
            "interior_share": float(took_interior.mean()),
            "pdms_of_interior_picks": float(truth[rows, picked][took_interior].mean()) if took_interior.any() else None,
            "pdms_of_its_endpoint_pick_there": float(truth[rows, endpoint_pick][took_interior].mean())
            if took_interior.any()
            else None,
        },
    }


def _median_ms(fn, scenes: int) -> float:
    fn(0)  # warm-up
    times = []
    for i in range(scenes):
        start = time.perf_counter()
        fn(i)
        times.append(1000 * (time.perf_counter() - start))
    return float(np.median(times))


def measure_latency(
    fast: DiffusionPlanner, slow: DiffusionPlanner, scorer: TrajectoryScorer, split: dict, scenes: int = LATENCY_SCENES
) -> dict:
    """Per-scene latencies (ms, batch 1, one thread, medians) of each path's parts."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    n = min(scenes, len(split["entries"]))
    one = [{k: v[i : i + 1] for k, v in split["obs"].items()} for i in range(n)]
    scenes = [e.cache for e in split["entries"][:n]]  # the scorer's forecast features read each scene's map and route
    try:
        parts = {
            "fast": _median_ms(lambda i: fast.plan(one[i]), n),
            "slow": _median_ms(lambda i: slow.plan(one[i]), n),
            "scorer_1": _median_ms(
                lambda i: scorer.score(one[i], split["candidates"][i : i + 1, :1], scenes[i : i + 1]), n
            ),
            "scorer_11": _median_ms(
                lambda i: scorer.score(one[i], split["candidates"][i : i + 1], scenes[i : i + 1]), n
            ),
        }
    finally:
        torch.set_num_threads(threads)
    parts["hybrid"] = parts["fast"] + parts["slow"] + parts["scorer_11"]
    return parts


def split_sizes(train_limit: int | None, eval_limit: int | None) -> dict[str, int]:
    """Scenes of train / val / test a run with these limits uses: a finished seed is reused only at
    the same sizes (a split that grows, or another limit, makes its table another measurement)."""
    return {
        name: min(limit, split_size(f"synthetic-{name}")) if limit else split_size(f"synthetic-{name}")
        for name, limit in (("train", train_limit), ("val", eval_limit), ("test", eval_limit))
    }


def run_selection(
    fast_dir: str,
    slow_dir: str,
    out: str = "results/selection.json",
    seed: int = 0,
    train_limit: int | None = None,
    scorer_epochs: int = 30,
    threads: int = 2,
    eval_limit: int | None = None,
    scorer_out: str | None = None,
    sources: dict[str, str] | None = None,
    controls: dict[str, str] | None = None,
) -> dict:
    """`sources` may give each split's scenes another way (e.g. a scene store of it, with its
    stored PDM-Closed): {"train": ..., "val": ..., "test": ...}; by default the generated splits.
    `controls`: {name: saved planner folder} of single planners beside the branches."""
    torch.set_num_threads(threads)
    fast, slow = DiffusionPlanner.load(fast_dir), DiffusionPlanner.load(slow_dir)
    specs = {name: f"synthetic-{name}" for name in ("train", "val", "test")} | dict(sources or {})
    splits = {
        name: _split(
            scene_cache(specs[name], OBSERVATION, train_limit if name == "train" else eval_limit),
            fast,
            slow,
            seed,
            samples=name == "test",
        )
        for name in ("train", "val", "test")
    }
    rng = np.random.default_rng(seed)
    for split in splits.values():
        split["candidates"] = interpolate(split["fast"], split["slow"])  # [N, 11, 8, 3]: fast first, slow last
        split["truth"] = _true(split["entries"], split["candidates"])
        split["forecast"] = forecast_features(split["obs"], [e.cache for e in split["entries"]], split["candidates"])
    train = splits["train"]
    extra = perturbed_pair(train["fast"], train["slow"], 6, rng)
    plans = np.concatenate([train["candidates"], extra], axis=1)
    extra_truth = _true(train["entries"], extra)
    data = {
        "obs": train["obs"],
        "plans": plans,
        "labels": {n: np.concatenate([train["truth"][n], extra_truth[n]], axis=1) for n in HEADS},
        "forecast": np.concatenate(
            [train["forecast"], forecast_features(train["obs"], [e.cache for e in train["entries"]], extra)], axis=1
        ),
    }
    scorer = train_scorer(
        data,
        ScorerTrainConfig(
            epochs=scorer_epochs,
            seed=seed,
            out=scorer_out or str(Path(out).parent / "scorer"),
            progress=False,
            threads=threads,
        ),
    )
    for split in splits.values():
        split["meta"] = scorer.score(split["obs"], split["candidates"], forecast=split["forecast"])["meta"]
    val, test = splits["val"], splits["test"]
    singles = {"fast": {split: splits[split]["truth"]["PDMS"][:, 0] for split in ("val", "test")}}
    singles["slow"] = {split: splits[split]["truth"]["PDMS"][:, 10] for split in ("val", "test")}
    for name, folder in (controls or {}).items():
        singles[f"control_{name}"] = control_pdms(DiffusionPlanner.load(folder), val, test)
    quality = scorer_quality(
        scorer,
        {
            "obs": test["obs"],
            "plans": test["candidates"],
            "forecast": test["forecast"],
            "labels": {n: test["truth"][n] for n in HEADS},
        },
    )
    latency = measure_latency(fast, slow, scorer, test)

    def pdms_of(split, choice):
        return float(split["truth"]["PDMS"][np.arange(len(choice)), choice].mean())

    def dual_choice(split, gamma):
        fast_ok = split["meta"][:, 0] >= gamma
        return np.where(fast_ok, 0, np.argmax(split["meta"], axis=1)), ~fast_ok

    def dual_ms(slow_share):
        return latency["fast"] + latency["scorer_1"] + slow_share * (latency["slow"] + latency["scorer_11"])

    gammas = np.quantile(val["meta"][:, 0], np.linspace(0.0, 0.5, 26))
    feasible = [
        (pdms_of(val, dual_choice(val, g)[0]), -g, g) for g in gammas if dual_choice(val, g)[1].mean() <= MAX_SLOW_SHARE
    ]
    gamma = max(feasible)[2]
    n = len(test["entries"])
    truth = test["truth"]["PDMS"]
    sampled = {name: _true(test["entries"], test["samples"][name])["PDMS"] for name in ("fast", "slow")}  # [N, 6]
    endpoints = np.where(test["meta"][:, 0] >= test["meta"][:, -1], 0, 10)
    rule = np.where(rule_based_choice(test["obs"], test["candidates"][:, [0, -1]]) == 1, 10, 0)
    hybrid = np.argmax(test["meta"], axis=1)
    dual, slow_calls = dual_choice(test, gamma)
    oracle_of_two = np.maximum(truth[:, 0], truth[:, 10])
    rows = [
        *({"method": name, "PDMS": float(pdms["test"].mean())} for name, pdms in singles.items()),
        *(
            {"method": f"{name}_best_of_{k}", "PDMS": float(sampled[name][:, :k].max(1).mean())}
            for name in ("fast", "slow")
            for k in (3, 6)
        ),
        {"method": "oracle_best_of_2", "PDMS": float(oracle_of_two.mean())},
        {
            "method": "oracle_best_of_6",
            "PDMS": float(np.concatenate([sampled["fast"][:, :3], sampled["slow"][:, :3]], 1).max(1).mean()),
        },
        {"method": "oracle_best_of_11", "PDMS": float(truth.max(axis=1).mean())},
        {"method": "trajectory_mean", "PDMS": pdms_of(test, np.full(n, 5))},
        {"method": "rule_based", "PDMS": pdms_of(test, rule)},
        {"method": "forecast_rule", "PDMS": pdms_of(test, forecast_rule_choice(test["forecast"]))},
        {"method": "adaptive_alpha", "PDMS": pdms_of(test, _adaptive_alpha(train, test, seed))},
        {"method": "scorer_endpoints_only", "PDMS": pdms_of(test, endpoints)},
        {"method": "hybriddrive", "PDMS": pdms_of(test, hybrid)},
        {
            "method": "dualdrive",
            "PDMS": pdms_of(test, dual),
            "gamma": float(gamma),
            "slow_share": float(slow_calls.mean()),
            "val_slow_share": float(dual_choice(val, gamma)[1].mean()),
            "mean_ms": dual_ms(float(slow_calls.mean())),
        },
    ]
    sweep = []  # DualDrive's trade-off on test over val-quantile gammas (share of fast plans kept from 1 to ~0)
    for g in [-np.inf, *np.quantile(val["meta"][:, 0], np.linspace(0.05, 1.0, 20)), np.inf]:
        choice, calls = dual_choice(test, g)
        sweep.append(
            {
                "gamma": float(g),
                "fast_share": float(1 - calls.mean()),
                "PDMS": pdms_of(test, choice),
                "mean_ms": dual_ms(float(calls.mean())),
            }
        )
    scenes = np.arange(n)
    per_scene = {
        **{name: pdms["test"] for name, pdms in singles.items()},
        "scorer_endpoints_only": truth[scenes, endpoints],
        "hybriddrive": truth[scenes, hybrid],
        "dualdrive": truth[scenes, dual],
    }
    best = truth.max(axis=1)
    tail = {
        name: {str(g): int(np.sum(best - per_scene[name] > g)) for g in TAIL_GAPS}
        for name in ("hybriddrive", "dualdrive", "scorer_endpoints_only")
    }
    val_best = val_chosen(singles)
    paired = {
        "val_best_single": val_best,
        "methods": {
            method: {
                "against_val_best_single": paired_bootstrap(
                    per_scene[method], per_scene[val_best], seed=seed
                ).as_dict(),
                "against_single": {
                    name: paired_bootstrap(per_scene[method], per_scene[name], seed=seed).as_dict() for name in singles
                },
                "against_endpoints_only": paired_bootstrap(
                    per_scene[method], per_scene["scorer_endpoints_only"], seed=seed
                ).as_dict(),
                "oracle_gap_closed": gap_closed_if_any(
                    per_scene[method], per_scene[val_best], oracle_of_two, seed=seed
                ),
            }
            for method in ("hybriddrive", "dualdrive")
        },
    }
    by = {r["method"]: r["PDMS"] for r in rows}
    better = max(by["fast"], by["slow"])
    gap = by["oracle_best_of_11"] - better
    result = {
        "rows": rows,
        "seed": seed,
        "scenes": n,
        "scorer_quality": quality,
        "dualdrive_sweep": sweep,
        "tail_risk": tail,
        "hybrid_recovers_oracle_gap": (by["hybriddrive"] - better) / gap if gap > 0 else float("nan"),
        "paired": paired,  # per-scene paired bootstrap intervals: the wrappers against the val-chosen branch
        "candidates": candidate_diagnostics(truth, test["meta"], candidate_alphas()),
        "latency_ms": latency,
        "fast_dir": fast_dir,
        "slow_dir": slow_dir,
        "controls": dict(controls or {}),
        "scorer_config": dataclasses.asdict(scorer.config),
        "table_version": TABLE_VERSION,
        "split_sizes": {name: len(split["entries"]) for name, split in splits.items()},
    }
    write_json(out, result)
    return result


def aggregate(results: Sequence[dict]) -> dict:
    """Mean and spread (sample std over seeds) of every row, the sweep and the tail counts."""
    methods = [r["method"] for r in results[0]["rows"]]
    rows = []
    for method in methods:
        values = np.array([next(x["PDMS"] for x in r["rows"] if x["method"] == method) for r in results])
        row = {
            "method": method,
            "PDMS": float(values.mean()),
            "spread": seed_spread(values),
            "per_seed": values.tolist(),
        }
        if method == "dualdrive":
            for key in ("slow_share", "mean_ms", "gamma"):
                row[key] = float(np.mean([next(x[key] for x in r["rows"] if x["method"] == method) for r in results]))
        rows.append(row)
    by = {r["method"]: r for r in rows}
    per_seed_better = np.maximum(by["fast"]["per_seed"], by["slow"]["per_seed"])
    gain = np.array(by["hybriddrive"]["per_seed"]) - per_seed_better
    gap = np.array(by["oracle_best_of_11"]["per_seed"]) - per_seed_better
    sweep = [
        {k: float(np.mean([r["dualdrive_sweep"][i][k] for r in results])) for k in ("fast_share", "PDMS", "mean_ms")}
        for i in range(len(results[0]["dualdrive_sweep"]))
    ]
    better_branch = "fast" if by["fast"]["PDMS"] >= by["slow"]["PDMS"] else "slow"
    val_best = [r["paired"]["val_best_single"] for r in results]
    val_best_pdms = np.array([by[name]["per_seed"][i] for i, name in enumerate(val_best)])
    hybrid_ms = float(np.mean([r["latency_ms"]["hybrid"] for r in results]))
    checks = {
        "hybrid_gain_over_better_branch": float(gain.mean()),
        "hybrid_gain_spread": seed_spread(gain),
        "hybrid_beats_better_branch_by_2_spreads": bool(
            by["hybriddrive"]["PDMS"] - by[better_branch]["PDMS"]
            > 2 * max(by["hybriddrive"]["spread"], by[better_branch]["spread"])
        ),
        "hybrid_gain_exceeds_2_paired_spreads": bool(len(gain) > 1 and gain.mean() > 2 * seed_spread(gain)),
        "hybrid_recovers_oracle_gap": float(np.mean(gain / np.where(gap > 0, gap, np.nan))),
        "within_best_of_6_below_cross_best_of_2": bool(
            max(by["fast_best_of_6"]["PDMS"], by["slow_best_of_6"]["PDMS"]) < by["oracle_best_of_2"]["PDMS"]
        ),
        "dual_within_0.3_of_better_branch": bool(by["dualdrive"]["PDMS"] >= by[better_branch]["PDMS"] - 0.003),
        "dual_slow_share_at_most_0.3": bool(by["dualdrive"]["slow_share"] <= MAX_SLOW_SHARE),
        "dual_latency_vs_hybrid": hybrid_ms / by["dualdrive"]["mean_ms"],
    }
    for method in ("hybriddrive", "dualdrive"):
        gains = np.array(by[method]["per_seed"]) - val_best_pdms
        checks[f"{method}_gain_over_val_best_single"] = float(gains.mean())
        checks[f"{method}_gain_over_val_best_single_spread"] = seed_spread(gains)
        # the share of the gap from the val-chosen single planner to the oracle of the two branches it
        # closes, over the seeds with a gap (`hybrid_recovers_oracle_gap` is the older reading: from the
        # better branch on test to the Best-of-11 oracle)
        shares = gap_shares(results, method)
        checks[f"{method}_oracle_gap_closed"] = float(shares.mean()) if len(shares) else None
        checks[f"{method}_oracle_gap_closed_spread"] = seed_spread(shares)
    # an AUC needs both classes
    return {
        "rows": rows,
        "seeds": [r["seed"] for r in results],
        "val_best_single": val_best,
        "checks": checks,
        "paired": [r["paired"] for r in results],  # each seed's intervals over scenes
        "dualdrive_sweep": sweep,
        "tail_risk": {
            name: {g: float(np.mean([r["tail_risk"][name][g] for r in results])) for g in results[0]["tail_risk"][name]}
            for name in results[0]["tail_risk"]
        },
        "scorer_quality": {
            k: float(np.mean([r["scorer_quality"][k] for r in results if k in r["scorer_quality"]]))
            for k in dict.fromkeys(k for r in results for k in r["scorer_quality"])
        },
        "latency_ms": {k: float(np.mean([r["latency_ms"][k] for r in results])) for k in results[0]["latency_ms"]},
        "candidates": _mean_over_seeds([r["candidates"] for r in results]),
        "scenes": results[0]["scenes"],
    }


def gap_shares(results: Sequence[dict], method: str) -> np.ndarray:
    """Each seed's share of the oracle gap the wrapper closes, the seeds without a gap left out."""
    shares = [r["paired"]["methods"][method]["oracle_gap_closed"] for r in results]
    return np.array([share["share"] for share in shares if share is not None])


def _mean_over_seeds(values: list):
    """The mean of each number over seeds, nested structure kept (None where any seed has none)."""
    first = values[0]
    if isinstance(first, dict):
        return {k: _mean_over_seeds([v[k] for v in values]) for k in first}
    if isinstance(first, list):
        return [_mean_over_seeds([v[i] for v in values]) for i in range(len(first))]
    if first is None or any(v is None for v in values):
        return None
    return float(np.mean(values))


def run_study(
    pairs: Sequence[tuple[str, str]],
    out: str = "results/selection.json",
    scorer_epochs: int = 30,
    threads: int = 2,
    train_limit: int | None = None,
    eval_limit: int | None = None,
    controls: Sequence[dict[str, str]] | None = None,
) -> dict:
    """The table over seeds: one (fast, slow) pair of saved branches per seed (seed = position),
    and each seed's control planners ({name: folder}, e.g. from `control_folders`)."""
    folder = Path(out).parent
    results = []
    for seed, (fast_dir, slow_dir) in enumerate(pairs):
        path = folder / f"selection_seed{seed}.json"
        done = json.loads(path.read_text()) if path.exists() else {}
        seed_controls = dict(controls[seed]) if controls else {}
        same = (
            fast_dir,
            slow_dir,
            dataclasses.asdict(ScorerConfig()),
            TABLE_VERSION,
            split_sizes(train_limit, eval_limit),
            seed_controls,
        )
        if (
            done.get("fast_dir"),
            done.get("slow_dir"),
            done.get("scorer_config"),
            done.get("table_version"),
            done.get("split_sizes"),
            done.get("controls", {}),
        ) == same:
            results.append(done)  # a finished seed (same branches, scorer design, rows and scenes) is not rerun
            continue
        results.append(
            run_selection(
                fast_dir,
                slow_dir,
                str(path),
                seed,
                train_limit,
                scorer_epochs,
                threads,
                eval_limit,
                scorer_out=str(folder / f"scorer_seed{seed}"),
                controls=seed_controls,
            )
        )
    summary = aggregate(results)
    write_json(out, summary)
    return summary


def val_chosen(singles: dict[str, dict]) -> str:
    """The single planner the wrappers are measured against: the one a user would deploy, best mean
    PDMS on val (`singles[name]["val"]`, per scene), never on test; the first listed wins a tie."""
    return max(singles, key=lambda name: singles[name]["val"].mean())


def control_folders(templates: Sequence[str], seeds: int) -> list[dict[str, str]]:
    """NAME=FOLDER items, "{seed}" in FOLDER standing for each seed -> one {name: folder} per seed;
    a missing folder is named before any work starts."""
    parsed = []
    for item in templates:
        name, _, template = item.partition("=")
        if not name or not template:
            raise SpecError(f"--control takes NAME=FOLDER (with {{seed}} for the seed), got {item!r}")
        if name in dict(parsed):
            raise SpecError(f"--control: the name {name!r} is given twice")
        parsed.append((name, template))
    out = [{name: template.replace("{seed}", str(seed)) for name, template in parsed} for seed in range(seeds)]
    missing = [folder for per_seed in out for folder in per_seed.values() if not Path(folder).is_dir()]
    if missing:
        raise SpecError(f"--control: no saved planner at {missing}")
    return out


def _arguments(parser) -> None:
    parser.add_argument(
        "planners", nargs="+", help="FAST SLOW [FAST SLOW ...]: one pair of saved branch folders per seed"
    )
    parser.add_argument("--out", default="results/selection.json", help="the aggregate; per-seed tables beside it")
    parser.add_argument("--scorer-epochs", type=positive_int, default=30)
    parser.add_argument(
        "--train-limit",
        type=positive_int,
        default=None,
        help="scorer training scenes (default: all of synthetic-train)",
    )
    parser.add_argument("--eval-limit", type=positive_int, default=None, help="val / test scenes (default: all)")
    parser.add_argument(
        "--control",
        action="append",
        default=[],
        metavar="NAME=FOLDER",
        help="a control planner per seed ('{seed}' in FOLDER is the seed): vit=results/controls/seed{seed}/vit/il/best",
    )


def _run(args) -> int:
    branches = pairs(args.planners, "rq3_selection")
    result = run_study(
        branches,
        args.out,
        args.scorer_epochs,
        train_limit=args.train_limit,
        eval_limit=args.eval_limit,
        controls=control_folders(args.control, len(branches)),
    )
    for row in result["rows"]:
        print(f"{row['method']:>24}  PDMS {100 * row['PDMS']:.1f} +- {100 * row['spread']:.1f}")
    print_json(result["checks"])
    return 0


COMMAND = Command(
    "the RQ3 selection table (branches, Best-of-n, oracles, HybridDrive, DualDrive) over seeds", _arguments, _run
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.rq3_selection")


if __name__ == "__main__":
    sys.exit(main())
