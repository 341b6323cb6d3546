"""`make bench-rl`: for both demo branches and 3 seeds, IL to its validation plateau, then RL at
the default reward weights (the `evaluated-plan` recipe; `--recipe recogdrive` for
ReCogDrive's); both planners scored on synthetic-test (v1 PDMS and sub-scores, v2 LK and HC) and
for v2 EC on the real Argoverse 2 windows (the synthetic scenes are single frames; EC needs a frame's
predecessor). The six runs share two worker processes. One JSON line per run, then a summary line
per branch.

Runs already finished in `--out` are not retrained, only scored again: `python -m experiments.bench_rl
--out <an earlier bench's folder>` re-measures its planners on the current synthetic-test. A row's
`wall_s` is the IL + RL training time the runs recorded; `bench_s` what this bench spent on it."""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
import time
from concurrent.futures import as_completed
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from navplan.envs.atomic import atomic_path, strict_json
from navplan.envs.processes import process_pool
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.commands import Command, json_object, positive_int, run_command
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.data import evaluate_extended_comfort, evaluate_planner
from navplan.rl.imitation import ILConfig, train_il
from navplan.rl.refine import RECIPES, RLConfig, refine

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class BenchArgs:
    """What the bench runs; every field is a `--flag` of `make bench-rl ARGS=...` / `python -m experiments.bench_rl`."""

    il_steps: int = 1500
    """IL steps of each run (to the validation plateau)."""
    recipe: str = "evaluated-plan"
    """The RL recipe (`rl.refine.RECIPES`)."""
    rl_steps: int | None = None
    """RL steps (default: the recipe's)."""
    options: dict = field(default_factory=dict)
    """RLConfig fields over the recipe's (a variant benched without a new recipe)."""
    workers: int = 2
    seeds: tuple[int, ...] = (0, 1, 2)
    out: str = "results/bench_rl"
    """Runs already finished here are not retrained, only scored again."""
    il_from: str | None = None
    """A folder of finished IL runs `<branch>/seed<S>` made with these IL settings (e.g. the selection study's
    `results/branches`): copied in and resumed (a no-op) instead of retrained."""
    av2: str = str(REPO / "tests" / "data" / "argoverse2")
    """Consecutive real frames on which EC is measured (44 of the repository's 47 Argoverse 2 windows have
    their predecessor)."""

    @property
    def steps(self) -> int:
        return self.rl_steps if self.rl_steps is not None else RECIPES[self.recipe].get("steps", RLConfig.steps)


def test_scores(planner: DiffusionPlanner, test, consecutive=None) -> dict:
    """v1 and v2 sub-scores on `test`; EC on `consecutive` (a cache of consecutive frames) when given."""
    v1 = evaluate_planner(planner, test, "v1")
    v2 = evaluate_planner(planner, test, "v2")
    scores = {
        "pdms": v1["PDMS"],
        "c": v1["C"],
        "ep": v1["EP"],
        "nc": v1["NC"],
        "dac": v1["DAC"],
        "lk": v2["LK"],
        "hc": v2["HC"],
        "epdms": v2["EPDMS"],
    }
    if consecutive is not None:
        scores["ec"] = evaluate_extended_comfort(planner, consecutive)["EC"]
    return scores


def reuse_il_run(source: str, config: ILConfig) -> None:
    """Copy a finished IL run in; `train_il` then returns it only if its fingerprint is this bench's
    settings (thread counts may differ), else refuses it by name."""
    shutil.copytree(source, config.out, ignore=shutil.ignore_patterns("tensorboard"))


def run(args: BenchArgs, branch: str, seed: int, test, consecutive=None) -> dict:
    folder = f"{args.out}/{branch}/seed{seed}"
    started = time.time()
    il = ILConfig(
        branch=branch,
        seed=seed,
        steps=args.il_steps,
        freeze_backbone=branch == "slow",
        val_limit=120,
        eval_every=250,
        out=f"{folder}/il",
        progress=False,
        threads=1,
    )
    if args.il_from and not os.path.exists(il.out):
        reuse_il_run(f"{args.il_from}/{branch}/seed{seed}", il)
    il_run = train_il(il)
    il_scores = test_scores(DiffusionPlanner.load(f"{folder}/il/best"), test, consecutive)
    rl_config = RLConfig(
        **{**RECIPES[args.recipe], "steps": args.steps, **args.options},
        init=f"{folder}/il/best",
        seed=seed,
        out=f"{folder}/rl",
        progress=False,
        threads=1,
    )
    rl = refine(rl_config)
    # the RL checkpoint with the best val PDMS among its evaluations (the IL start is not a candidate)
    rl_scores = test_scores(DiffusionPlanner.load(f"{folder}/rl/best"), test, consecutive)
    row = {
        "bench": "rl",
        "branch": branch,
        "seed": seed,
        "recipe": args.recipe,
        "options": args.options,
        "rl_steps": args.steps,
        "best_step": rl["best_step"],
        **({"speed_scale": round(rl["speed_scale"], 4)} if "speed_scale" in rl else {}),
    }  # a learnt scale (`speed_scale_lr`) of the best checkpoint
    for key in il_scores:
        row[f"{key}_il"], row[f"{key}_rl"] = round(100 * il_scores[key], 2), round(100 * rl_scores[key], 2)
    # wall_s: IL + RL training time as each run measured it (a finished run found in OUT keeps its own figures)
    row.update(
        {
            "wall_s": round(il_run["wall_s"] + rl["wall_s"], 1),
            "bench_s": round(time.time() - started, 1),
            "plans_per_s": round(rl["plans_per_s"], 1),
            "score_share": round(rl["score_share"], 3),
            "step_budget": {key: round(value, 5) for key, value in rl.get("step_budget", {}).items()},
        }
    )
    return row


@lru_cache(maxsize=2)
def _scenes(spec: str):
    """A worker's scene cache of `spec`, built once for all the runs it is given."""
    return scene_cache(spec, OBSERVATION)


def _job(args: BenchArgs, branch: str, seed: int) -> dict:
    torch.set_num_threads(1)  # two workers on two cores: more threads oversubscribe them
    return run(args, branch, seed, _scenes("synthetic-test"), _scenes(args.av2) if Path(args.av2).exists() else None)


def summarise(branch: str, rows: list[dict], av2: str = BenchArgs.av2) -> dict:
    """Mean IL / RL PDMS, the gain and its spread over seeds (sample std of the per-seed gains), the
    levels' own spreads, the LK / HC / EC drops; `holds` asks gain >= 1 and gain > 2 x the gain's
    spread with LK, HC and EC (where measured) within 1 point; `holds_over_level_spread` asks the
    gain to clear twice the larger spread of the IL and RL levels instead (seed-to-seed differences
    of IL included)."""
    gain = np.array([r["pdms_rl"] - r["pdms_il"] for r in rows])
    gain_spread = float(gain.std(ddof=1)) if len(gain) > 1 else 0.0
    level_spread = max(
        float(np.std([r[f"pdms_{k}"] for r in rows], ddof=1)) if len(rows) > 1 else 0.0 for k in ("il", "rl")
    )
    lk = float(np.mean([r["lk_il"] - r["lk_rl"] for r in rows]))
    hc = float(np.mean([r["hc_il"] - r["hc_rl"] for r in rows]))
    measured = all("ec_il" in r for r in rows)
    ec = float(np.mean([r["ec_il"] - r["ec_rl"] for r in rows])) if measured else None
    base = gain.mean() >= 1.0 and lk <= 1.0 and hc <= 1.0 and (ec is None or ec <= 1.0)
    return {
        "bench": "rl_summary",
        "branch": branch,
        "seeds": len(rows),
        "pdms_il": float(np.mean([r["pdms_il"] for r in rows])),
        "pdms_rl": float(np.mean([r["pdms_rl"] for r in rows])),
        "gain": float(gain.mean()),
        "gain_spread": gain_spread,
        "level_spread": level_spread,
        "lk_drop": lk,
        "hc_drop": hc,
        "ec_drop": ec
        if measured
        else f"not measured: no Argoverse 2 logs at {av2} (the synthetic scenes are single frames)",
        "holds": bool(base and gain.mean() > 2 * gain_spread),
        "holds_over_level_spread": bool(base and gain.mean() > 2 * level_spread),
    }


WINDOW = 25  # steps in the running mean of the training reward (16 scenes a step: a single step's mean is noise)


def plot_val_curves(out: str | Path = BenchArgs.out) -> Path:
    """`<out>/val_curves.png`: each RL run's val PDMS and its training batches' noise-free reward (a 25-step running
    mean) against the step, one panel per branch, one colour per seed: whether RL climbs on val or only on the scenes
    it trains on, or wanders within the evaluation noise, is seen here before it is read from the table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for axis, branch in zip(axes, ("fast", "slow"), strict=False):
        for colour, log in zip(plt.cm.tab10.colors, sorted(Path(out, branch).glob("seed*/rl/log.csv")), strict=False):
            rows = list(csv.DictReader(log.open()))
            val = [(int(float(r["step"])), 100 * float(r["val_PDMS"])) for r in rows if r.get("val_PDMS")]
            train = [
                (int(float(r["step"])), 100 * float(r["reward_deterministic"]))
                for r in rows
                if r.get("reward_deterministic")
            ]
            if val:
                axis.plot(*zip(*val, strict=False), "o-", color=colour, label=f"{log.parts[-3]} val")
            if len(train) >= WINDOW:
                steps, reward = zip(*train, strict=False)
                axis.plot(
                    steps[WINDOW - 1 :],
                    np.convolve(reward, np.ones(WINDOW) / WINDOW, "valid"),
                    ":",
                    color=colour,
                    alpha=0.6,
                    label=f"{log.parts[-3]} train",
                )
        axis.set(title=f"{branch} branch", xlabel="RL step", ylabel="PDMS %")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    fig.tight_layout()
    path = Path(out, "val_curves.png")
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def bench(args: BenchArgs) -> int:
    jobs = [(branch, seed) for branch in ("fast", "slow") for seed in args.seeds]
    rows: dict[str, list[dict]] = {"fast": [], "slow": []}
    with process_pool(args.workers) as pool:
        futures = {pool.submit(_job, args, *job): job for job in jobs}
        for future in as_completed(futures):
            row = future.result()
            budget = row.pop("step_budget")
            rows[row["branch"]].append(row)
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)
            # where an RL step's time goes (mean seconds per step of the run)
            step_row = {"bench": "rl_step", "branch": row["branch"], "seed": row["seed"], **budget}
            print(json.dumps(strict_json(step_row), allow_nan=False), flush=True)
    for branch, branch_rows in rows.items():
        summary = summarise(branch, sorted(branch_rows, key=lambda r: r["seed"]), args.av2)
        print(json.dumps(strict_json(summary), allow_nan=False), flush=True)
    print(json.dumps({"bench": "rl_plot", "path": str(plot_val_curves(args.out))}), flush=True)
    return 0


def _arguments(parser) -> None:
    parser.add_argument("--il-steps", type=positive_int, default=BenchArgs.il_steps, help="IL steps of each run")
    parser.add_argument("--recipe", choices=sorted(RECIPES), default=BenchArgs.recipe, help="the RL recipe")
    parser.add_argument("--rl-steps", type=positive_int, default=None, help="RL steps (default: the recipe's)")
    parser.add_argument(
        "--options", type=json_object, default={}, metavar="JSON", help="RLConfig fields over the recipe's"
    )
    parser.add_argument("--workers", type=positive_int, default=BenchArgs.workers)
    parser.add_argument("--seeds", type=positive_int_list, default=BenchArgs.seeds, metavar="0,1,2")
    parser.add_argument("--out", default=BenchArgs.out, help="runs finished here are scored again, not retrained")
    parser.add_argument(
        "--il-from", default=None, metavar="FOLDER", help="finished IL runs <branch>/seed<S> to copy in"
    )
    parser.add_argument("--av2", default=BenchArgs.av2, metavar="FOLDER", help="Argoverse 2 logs EC is measured on")


def positive_int_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


COMMAND = Command(
    "IL then RL for both branches over seeds, gains against the spread over seeds (JSON lines)",
    _arguments,
    lambda args: bench(BenchArgs(**{f.name: getattr(args, f.name) for f in fields(BenchArgs)})),
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.bench_rl")


if __name__ == "__main__":
    sys.exit(main())
