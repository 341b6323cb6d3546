"""What RL could learn that its controls cannot: upper bounds beside the IL planner, per scenario tag.

For each seed the branch is trained as `make bench-rl` trains it (`rl.branch_training.training_configs`:
the common pretraining budget, then IL; a finished run is reused), then on synthetic-test:
- `il`: the IL planner's deterministic plans (eta 0);
- `speed_scale_control`: those plans eased to the one speed scale best on val (the control RL must
  beat; the grid and easing of `make bench-rl`);
- `speed_scale_oracle`: the best scale of the same grid for each test scene (what a per-scene speed
  choice could reach; the control cannot);
- `best_of_6`, `best_of_16`: the best of the first 6 and of all 16 of the planner's own eta-1 samples per
  scene (what RL's exploration around the planner can find);
- `seed_pairs`: the within-family control of complementarity, the best of two seeds of the same branch
  per scene and the scenes where they differ decisively (|dPDMS| > 0.2), averaged over the seed pairs.
Means per tag over the seeds with their spread (sample std over seeds), v1 PDMS.

    python -m experiments.rl_bounds --out docs/results/rl_bounds_2026-12-25.json
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from navplan.core.atomic import atomic_path, write_json
from navplan.core.processes import process_pool
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.cli.commands import Command, positive_int, print_json, run_command
from navplan.evaluation.paired import seed_spread
from navplan.policies.branches import OBSERVATION
from navplan.policies.diffusion import scaled_plans
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.branch_training import EASING, SCALE_GRID, VAL_SCENES, training_configs
from navplan.rl.data import backbone_tokens_of, planner_plans
from navplan.rl.imitation import train_il
from navplan.rl.pretrain import pretrain_backbone
from navplan.scoring import score_many

BOUNDS = ("il", "speed_scale_control", "speed_scale_oracle", "best_of_6", "best_of_16")
DECISIVE_GAP = 0.2  # PDMS: two plans this far apart decide a scene (as `evaluation.selection_tables`)
SAMPLES = 16


def train(folder: str, branch: str, seed: int, pretrain_steps: int, il_steps: int) -> str:
    """Pretraining and IL of one seed as the RL bench runs them (resumed where finished): the IL best."""
    torch.set_num_threads(1)
    pretrain, il = training_configs(folder, branch, seed, pretrain_steps, il_steps)
    pretrain_backbone(pretrain)
    train_il(il)
    return f"{folder}/il/best"


def per_scene_pdms(cache, plans: np.ndarray) -> np.ndarray:
    """[S] v1 PDMS of one plan per scene of `cache`."""
    entries = [cache.get(i) for i in range(len(cache))]
    return np.array([r.PDMS[0] for r in score_many([(e.cache, p[None]) for e, p in zip(entries, plans, strict=True)])])


def ego_speeds(cache) -> np.ndarray:
    return np.array([np.hypot(*cache.get(i).observation["ego_status"][4:6]) for i in range(len(cache))])


def scale_table(cache, plans: np.ndarray) -> np.ndarray:
    """[len(SCALE_GRID), S] PDMS of the plans eased to every scale of the grid."""
    speeds = ego_speeds(cache)
    return np.stack([per_scene_pdms(cache, scaled_plans(plans, s, speeds, EASING)) for s in SCALE_GRID])


def bounds_of_seed(planner_dir: str, test_limit: int | None) -> dict:
    """Per test scene: its tags and the PDMS of every bound (the scale chosen on val recorded)."""
    torch.set_num_threads(1)
    planner = DiffusionPlanner.load(planner_dir)
    val = scene_cache("synthetic-val", OBSERVATION, VAL_SCENES)
    test = scene_cache("synthetic-test", OBSERVATION, test_limit)
    val_table = scale_table(val, planner_plans(planner, val, tokens=backbone_tokens_of(planner, val)))
    chosen = int(np.argmax(val_table.mean(axis=1)))
    tokens = backbone_tokens_of(planner, test)
    plans = planner_plans(planner, test, tokens=tokens)
    test_table = scale_table(test, plans)
    samples = np.stack(
        [per_scene_pdms(test, planner_plans(planner, test, eta=1.0, seed=k, tokens=tokens)) for k in range(SAMPLES)]
    )
    return {
        "planner": planner_dir,
        "val_scale": SCALE_GRID[chosen],
        "tags": [list(test.get(i).cache.scene.tags) for i in range(len(test))],
        "il": per_scene_pdms(test, plans).tolist(),
        "speed_scale_control": test_table[chosen].tolist(),
        "speed_scale_oracle": test_table.max(axis=0).tolist(),
        "best_of_6": samples[:6].max(axis=0).tolist(),
        "best_of_16": samples.max(axis=0).tolist(),
    }


def per_tag(seeds: list[dict]) -> dict:
    """{tag: {bound: {"mean", "spread", "per_seed"}, "scenes"}} over the seeds (percent of PDMS)."""
    table = defaultdict(dict)
    tags = sorted({"all", *(t for tags in seeds[0]["tags"] for t in tags)})
    for tag in tags:
        rows = [i for i, scene_tags in enumerate(seeds[0]["tags"]) if tag == "all" or tag in scene_tags]
        table[tag]["scenes"] = len(rows)
        for bound in BOUNDS:
            values = [100 * float(np.mean(np.asarray(seed[bound])[rows])) for seed in seeds]
            table[tag][bound] = {"mean": float(np.mean(values)), "spread": seed_spread(values), "per_seed": values}
    return dict(table)


def seed_pairs(seeds: list[dict]) -> dict:
    """{tag: {"single", "best_of_2", "decisive_share"}} averaged over every pair of seeds: the IL planner
    of one seed, the per-scene best of two seeds' IL planners, and the share of scenes where the two
    differ by more than DECISIVE_GAP (percent)."""
    from itertools import combinations

    table = {}
    tags = sorted({"all", *(t for tags in seeds[0]["tags"] for t in tags)})
    pairs = list(combinations(range(len(seeds)), 2))
    for tag in tags:
        rows = [i for i, scene_tags in enumerate(seeds[0]["tags"]) if tag == "all" or tag in scene_tags]
        entry = {"single": [], "best_of_2": [], "decisive_share": []}
        for a, b in pairs:
            first, second = (np.asarray(seeds[k]["il"])[rows] for k in (a, b))
            entry["single"].append(100 * float((first.mean() + second.mean()) / 2))
            entry["best_of_2"].append(100 * float(np.maximum(first, second).mean()))
            entry["decisive_share"].append(100 * float((np.abs(first - second) > DECISIVE_GAP).mean()))
        table[tag] = {key: float(np.mean(values)) if values else None for key, values in entry.items()}
    return table


def plot(table: dict, path: Path) -> Path:
    """The bounds per tag, one bar group per tag, error bars the spread over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tags = [t for t in table if t != "all"]
    fig, axis = plt.subplots(figsize=(12, 4))
    width = 0.8 / len(BOUNDS)
    for k, bound in enumerate(BOUNDS):
        means = [table[t][bound]["mean"] for t in tags]
        spreads = [table[t][bound]["spread"] for t in tags]
        axis.bar(np.arange(len(tags)) + k * width, means, width, yerr=spreads, label=bound)
    axis.set_xticks(np.arange(len(tags)) + 0.4 - width / 2, tags, rotation=60, ha="right", fontsize=7)
    low = min(table[t][b]["mean"] for t in tags for b in BOUNDS)
    axis.set(
        ylabel="PDMS %",
        ylim=(10 * (low // 10) - 5, 100),
        title="What RL could learn that the speed-scale control cannot",
    )
    axis.legend(fontsize=7, ncol=len(BOUNDS), loc="lower center", bbox_to_anchor=(0.5, 1.08))
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def run_study(
    out: str, branch: str = "fast", seeds: tuple[int, ...] = (0, 1, 2), pretrain_steps: int = 100,
    il_steps: int = 1500, runs: str = "results/rl_bounds", test_limit: int | None = None, workers: int = 2,
) -> dict:  # fmt: skip
    """Train (or reuse) each seed's IL planner, then measure its bounds; both stages in `workers` processes."""
    with process_pool(workers) as pool:
        folders = [f"{runs}/{branch}/seed{s}" for s in seeds]
        n = len(seeds)
        planners = list(pool.map(train, folders, [branch] * n, seeds, [pretrain_steps] * n, [il_steps] * n))
        seeds_out = list(pool.map(bounds_of_seed, planners, [test_limit] * len(planners)))
    table = per_tag(seeds_out)
    result = {
        "branch": branch,
        "seeds": list(seeds),
        "pretrain_steps": pretrain_steps,
        "il_steps": il_steps,
        "scale_grid": list(SCALE_GRID),
        "easing": EASING,
        "val_scales": [s["val_scale"] for s in seeds_out],
        "tags": table,
        "seed_pairs": seed_pairs(seeds_out),
        "scenes": seeds_out,
    }
    write_json(out, result)
    plot(table, Path(out).with_suffix(".png"))
    return result


def _arguments(parser) -> None:
    parser.add_argument("--out", default="results/rl_bounds.json")
    parser.add_argument("--branch", default="fast", choices=("fast", "slow"))
    parser.add_argument("--seeds", type=positive_int, default=3, help="seeds 0 ... N-1")
    parser.add_argument("--pretrain-steps", type=positive_int, default=100)
    parser.add_argument("--il-steps", type=positive_int, default=1500)
    parser.add_argument("--runs", default="results/rl_bounds", help="where the IL runs are trained (or reused)")
    parser.add_argument("--test-limit", type=positive_int, default=None)
    parser.add_argument("--workers", type=positive_int, default=2)


def _run(args) -> int:
    result = run_study(
        args.out, args.branch, tuple(range(args.seeds)), args.pretrain_steps, args.il_steps, args.runs,
        args.test_limit, args.workers,
    )  # fmt: skip
    print_json({bound: result["tags"]["all"][bound] for bound in BOUNDS})
    return 0


COMMAND = Command("Upper bounds of what RL could learn beside its speed-scale control, per tag", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.rl_bounds")


if __name__ == "__main__":
    sys.exit(main())
