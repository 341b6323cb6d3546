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
from navplan.evaluation.paired import gap_closed_if_any, paired_bootstrap
from navplan.evaluation.selection_tables import (
    MAX_SLOW_SHARE,
    aggregate_selection,
    candidate_diagnostics,
    val_chosen,
)
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.training import stream_seed
from navplan.scoring.pdm_observation import FORECASTS
from navplan.scoring.scorer import score_many
from navplan.selection.candidates import candidate_alphas, interpolate
from navplan.selection.forecast import forecast_features
from navplan.selection.interaction import interaction_features_numpy
from navplan.selection.rules import forecast_rule_choice, rule_based_choice
from navplan.selection.scorer import HEADS, ScorerConfig, TrajectoryScorer
from navplan.selection.train_scorer import (
    ScorerTrainConfig,
    perturbed_pair,
    scorer_quality,
    train_scorer,
)

TABLE_VERSION = 4  # bump when a row is added or redefined: finished seeds of another version are rerun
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


def _adaptive_alpha(train: dict, test: dict, seed: int) -> np.ndarray:
    """Candidate index per test scene from a regression of the oracle's best alpha on the endpoints'
    interaction features [fast; slow; fast - slow] (fitted on train)."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    alphas = candidate_alphas()

    def inputs(split):
        f = interaction_features_numpy(split["obs"], split["candidates"][:, [0, -1]])
        return np.concatenate([f[:, 0], f[:, 1], f[:, 0] - f[:, 1]], axis=1)

    truth = train["truth"]["PDMS"]
    best = truth >= truth.max(axis=1, keepdims=True) - 1e-9
    target = (best * alphas).sum(1) / best.sum(1)  # the mean alpha of the tied best candidates
    model = HistGradientBoostingRegressor(max_iter=200, random_state=seed).fit(inputs(train), target)
    return np.abs(model.predict(inputs(test))[:, None] - alphas[None]).argmin(axis=1)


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


def split_sizes(
    train_limit: int | None, eval_limit: int | None, train_scenes: str = "synthetic-train"
) -> dict[str, int]:
    """Scenes of train / val / test a run with these limits uses: a finished seed is reused only at
    the same sizes (a split that grows, or another limit, makes its table another measurement)."""
    splits = {"train": train_scenes, "val": "synthetic-val", "test": "synthetic-test"}
    return {
        name: min(limit, split_size(splits[name])) if limit else split_size(splits[name])
        for name, limit in (("train", train_limit), ("val", eval_limit), ("test", eval_limit))
    }


@dataclasses.dataclass(frozen=True)
class ScorerDesign:
    """How the selection scorer is made: the scenes it trains on (the RL split is one no branch
    imitated), how its forecast features forecast the observed agents, and the weight of its
    within-scene ranking loss."""

    train_scenes: str = "synthetic-train"
    forecast_model: str = "constant_velocity"
    pairwise_weight: float = 0.0


def prepare_splits(
    fast, slow, specs: dict[str, str], seed: int, train_limit, eval_limit, forecast_model: str = "constant_velocity"
) -> dict[str, dict]:
    """Each split's branch plans, their 11 candidates (fast first, slow last), the candidates' true
    sub-scores and their forecast features; test also gets each branch's samples."""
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
    for split in splits.values():
        split["candidates"] = interpolate(split["fast"], split["slow"])  # [N, 11, 8, 3]
        split["truth"] = _true(split["entries"], split["candidates"])
        caches = [e.cache for e in split["entries"]]
        split["forecast"] = forecast_features(split["obs"], caches, split["candidates"], forecast_model)
    return splits


def train_selection_scorer(
    train: dict, seed: int, epochs: int, out: str, threads: int, design: ScorerDesign = ScorerDesign()
) -> TrajectoryScorer:
    """The learned scorer, trained on the train split's candidates and six perturbed pairs per scene."""
    extra = perturbed_pair(train["fast"], train["slow"], 6, np.random.default_rng(seed))
    extra_truth = _true(train["entries"], extra)
    data = {
        "obs": train["obs"],
        "plans": np.concatenate([train["candidates"], extra], axis=1),
        "labels": {n: np.concatenate([train["truth"][n], extra_truth[n]], axis=1) for n in HEADS},
        "forecast": np.concatenate(
            [
                train["forecast"],
                forecast_features(train["obs"], [e.cache for e in train["entries"]], extra, design.forecast_model),
            ],
            axis=1,
        ),
    }
    training = ScorerTrainConfig(
        epochs=epochs, seed=seed, out=out, progress=False, threads=threads, pairwise_weight=design.pairwise_weight
    )
    return train_scorer(data, training, ScorerConfig(forecast_model=design.forecast_model))


def single_planners(splits: dict[str, dict], controls: dict[str, str]) -> dict[str, dict[str, np.ndarray]]:
    """Per single planner (the two branches, then each control) its per-scene PDMS on val and test."""
    singles = {
        name: {s: splits[s]["truth"]["PDMS"][:, k] for s in ("val", "test")} for name, k in (("fast", 0), ("slow", 10))
    }
    for name, folder in controls.items():
        singles[f"control_{name}"] = control_pdms(DiffusionPlanner.load(folder), splits["val"], splits["test"])
    return singles


def pdms_of(split: dict, choice: np.ndarray) -> float:
    """The mean true PDMS of one chosen candidate per scene."""
    return float(split["truth"]["PDMS"][np.arange(len(choice)), choice].mean())


def dual_choice(split: dict, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """DualDrive's candidate per scene at threshold `gamma`, and where it called the slow branch."""
    fast_ok = split["meta"][:, 0] >= gamma
    return np.where(fast_ok, 0, np.argmax(split["meta"], axis=1)), ~fast_ok


def dual_gamma(val: dict) -> float:
    """The threshold chosen on val: the best PDMS among those calling the slow branch on at most
    `MAX_SLOW_SHARE` of the scenes (the higher threshold wins a tie)."""
    gammas = np.quantile(val["meta"][:, 0], np.linspace(0.0, 0.5, 26))
    feasible = [
        (pdms_of(val, dual_choice(val, g)[0]), -g, g) for g in gammas if dual_choice(val, g)[1].mean() <= MAX_SLOW_SHARE
    ]
    return max(feasible)[2]


def table_rows(train, val, test, singles, sampled, gamma, seed, dual_ms) -> list[dict]:
    """The study's table on test: single planners, best-of-k samples, oracles, the rule-based and
    learned selectors, HybridDrive and DualDrive."""
    n, truth = len(test["entries"]), test["truth"]["PDMS"]
    endpoints = np.where(test["meta"][:, 0] >= test["meta"][:, -1], 0, 10)
    rule = np.where(rule_based_choice(test["obs"], test["candidates"][:, [0, -1]]) == 1, 10, 0)
    dual, slow_calls = dual_choice(test, gamma)
    return [
        *({"method": name, "PDMS": float(pdms["test"].mean())} for name, pdms in singles.items()),
        *(
            {"method": f"{name}_best_of_{k}", "PDMS": float(sampled[name][:, :k].max(1).mean())}
            for name in ("fast", "slow")
            for k in (3, 6)
        ),
        {"method": "oracle_best_of_2", "PDMS": float(np.maximum(truth[:, 0], truth[:, 10]).mean())},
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
        {"method": "hybriddrive", "PDMS": pdms_of(test, np.argmax(test["meta"], axis=1))},
        {
            "method": "dualdrive",
            "PDMS": pdms_of(test, dual),
            "gamma": float(gamma),
            "slow_share": float(slow_calls.mean()),
            "val_slow_share": float(dual_choice(val, gamma)[1].mean()),
            "mean_ms": dual_ms(float(slow_calls.mean())),
        },
    ]


def dual_sweep(val: dict, test: dict, dual_ms) -> list[dict]:
    """DualDrive's trade-off on test over val-quantile thresholds (share of fast plans kept from 1 to ~0)."""
    sweep = []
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
    return sweep


def per_scene_pdms(test: dict, singles: dict, gamma: float) -> dict[str, np.ndarray]:
    """Each single planner's and each selector's true PDMS per test scene (what the intervals pair)."""
    truth, scenes = test["truth"]["PDMS"], np.arange(len(test["entries"]))
    endpoints = np.where(test["meta"][:, 0] >= test["meta"][:, -1], 0, 10)
    return {
        **{name: pdms["test"] for name, pdms in singles.items()},
        "scorer_endpoints_only": truth[scenes, endpoints],
        "hybriddrive": truth[scenes, np.argmax(test["meta"], axis=1)],
        "dualdrive": truth[scenes, dual_choice(test, gamma)[0]],
    }


def paired_intervals(per_scene: dict, singles: dict, val_best: str, oracle_of_two: np.ndarray, seed: int) -> dict:
    """Per wrapper, paired bootstrap intervals over test scenes against the val-chosen single planner,
    every single planner and the scorer's endpoint pick, and the share of the oracle gap it closes."""
    return {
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
    design: ScorerDesign = ScorerDesign(),
) -> dict:
    """One seed of the study. `sources` may give each split's scenes another way (e.g. a scene store of
    it, with its stored PDM-Closed): {"train": ..., "val": ..., "test": ...}; by default the generated
    splits, the scorer's from `design.train_scenes`. `controls`: {name: saved planner folder} of single
    planners beside the branches."""
    torch.set_num_threads(threads)
    fast, slow = DiffusionPlanner.load(fast_dir), DiffusionPlanner.load(slow_dir)
    specs = {"train": design.train_scenes, "val": "synthetic-val", "test": "synthetic-test"} | dict(sources or {})
    splits = prepare_splits(fast, slow, specs, seed, train_limit, eval_limit, design.forecast_model)
    train, val, test = splits["train"], splits["val"], splits["test"]
    scorer = train_selection_scorer(
        train, seed, scorer_epochs, scorer_out or str(Path(out).parent / "scorer"), threads, design
    )
    for split in splits.values():
        split["meta"] = scorer.score(split["obs"], split["candidates"], forecast=split["forecast"])["meta"]
    singles = single_planners(splits, controls or {})
    labelled = {"obs": test["obs"], "plans": test["candidates"], "forecast": test["forecast"]}
    quality = scorer_quality(scorer, labelled | {"labels": {n: test["truth"][n] for n in HEADS}})
    latency = measure_latency(fast, slow, scorer, test)

    def dual_ms(slow_share: float) -> float:
        return latency["fast"] + latency["scorer_1"] + slow_share * (latency["slow"] + latency["scorer_11"])

    gamma = dual_gamma(val)
    truth = test["truth"]["PDMS"]
    sampled = {name: _true(test["entries"], test["samples"][name])["PDMS"] for name in ("fast", "slow")}  # [N, 6]
    rows = table_rows(train, val, test, singles, sampled, gamma, seed, dual_ms)
    per_scene = per_scene_pdms(test, singles, gamma)
    best = truth.max(axis=1)
    tail = {
        name: {str(g): int(np.sum(best - per_scene[name] > g)) for g in TAIL_GAPS}
        for name in ("hybriddrive", "dualdrive", "scorer_endpoints_only")
    }
    val_best = val_chosen(singles)
    paired = paired_intervals(per_scene, singles, val_best, np.maximum(truth[:, 0], truth[:, 10]), seed)
    by = {r["method"]: r["PDMS"] for r in rows}
    better = max(by["fast"], by["slow"])
    gap = by["oracle_best_of_11"] - better
    result = {
        "rows": rows,
        "seed": seed,
        "scenes": len(test["entries"]),
        "scorer_quality": quality,
        "dualdrive_sweep": dual_sweep(val, test, dual_ms),
        "tail_risk": tail,
        "hybrid_recovers_oracle_gap": (by["hybriddrive"] - better) / gap if gap > 0 else float("nan"),
        "paired": paired,  # per-scene paired bootstrap intervals: the wrappers against the val-chosen branch
        "candidates": candidate_diagnostics(truth, test["meta"], candidate_alphas()),
        "latency_ms": latency,
        "fast_dir": fast_dir,
        "slow_dir": slow_dir,
        "controls": dict(controls or {}),
        "scorer_config": dataclasses.asdict(scorer.config),
        "scorer_design": dataclasses.asdict(design),
        "table_version": TABLE_VERSION,
        "split_sizes": {name: len(split["entries"]) for name, split in splits.items()},
    }
    write_json(out, result)
    return result


def run_study(
    pairs: Sequence[tuple[str, str]],
    out: str = "results/selection.json",
    scorer_epochs: int = 30,
    threads: int = 2,
    train_limit: int | None = None,
    eval_limit: int | None = None,
    controls: Sequence[dict[str, str]] | None = None,
    design: ScorerDesign = ScorerDesign(),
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
            dataclasses.asdict(ScorerConfig(forecast_model=design.forecast_model)),
            TABLE_VERSION,
            split_sizes(train_limit, eval_limit, design.train_scenes),
            seed_controls,
            dataclasses.asdict(design),
        )
        if (
            done.get("fast_dir"),
            done.get("slow_dir"),
            done.get("scorer_config"),
            done.get("table_version"),
            done.get("split_sizes"),
            done.get("controls", {}),
            done.get("scorer_design", dataclasses.asdict(ScorerDesign())),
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
                design=design,
            )
        )
    summary = aggregate_selection(results)
    write_json(out, summary)
    return summary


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
        "--scorer-scenes",
        default=ScorerDesign.train_scenes,
        help="the scorer's training scenes (synthetic-rl: scenes no branch imitated)",
    )
    parser.add_argument("--forecast-model", default=ScorerDesign.forecast_model, choices=FORECASTS)
    parser.add_argument("--pairwise-weight", type=float, default=ScorerDesign.pairwise_weight)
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
        design=ScorerDesign(args.scorer_scenes, args.forecast_model, args.pairwise_weight),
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
