"""`make bench-rl`: RL measured against its controls. For both demo branches and 3
seeds: the backbone pretrained (`rl.pretrain`), IL for a fixed number of steps with its best val
checkpoint kept (shared by every arm),
then each arm from that IL checkpoint:

- `recogdrive` and `evaluated-plan`: the two RL recipes (`rl.refine.RECIPES`);
- `control_speed_scale`: no training, the IL planner's plans eased to a speed scale (the recipe's
  2 m/s^2 easing) chosen on val on a 0.025 grid over [0.6, 1.1];
- `control_more_il`: IL continued from the IL checkpoint on the train plus RL scenes, for at least
  the RL arms' number of labelled plans and wall time, best-on-val checkpoint.

Each arm is scored on synthetic-test at eta 0 and eta 1 (v1 PDMS and sub-scores, v2 LK, HC, DDC,
TLC, EPDMS); the best RL arm and the best control are chosen on val per branch, and the gain is the
mean per-seed paired test difference. One JSON line per arm and run (`rl_arm`), the per-run IL-to-RL lines (`rl`,
one per recipe), where each RL step's time goes (`rl_step`), one `rl_summary` line per branch and
where the bench's wall time went (`rl_schedule`: the stores, then each stage's start and end).

The splits are built once into scene stores under `--stores`; a run's stages (IL, each RL
recipe, the more-IL control) are scheduled on the workers as their inputs finish. Runs already
finished in `--out` are not retrained, only scored again."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from navplan.core.atomic import strict_json
from navplan.core.fingerprint import code_identity, weights_digest
from navplan.core.processes import process_pool
from navplan.envs.scene_cache import SceneCache, scene_cache
from navplan.evaluation.build_store import VERSIONS, build_store
from navplan.evaluation.cli.commands import Command, json_object, positive_int, run_command
from navplan.evaluation.rl_tables import (
    RL_ARMS,
    plot_val_curves,
    summarise,
    summarise_arms,
    summarise_file,
)
from navplan.policies.branches import OBSERVATION
from navplan.policies.diffusion import scaled_plans
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.branch_training import (
    EASING,
    SCALE_GRID,
    VAL_SCENES,
    reuse_il_run,
    seconds_per_step,
    stored,
    training_configs,
)
from navplan.rl.data import backbone_tokens_of, evaluate_extended_comfort, mean_scores, planner_plans
from navplan.rl.imitation import train_il
from navplan.rl.pretrain import pretrain_backbone
from navplan.rl.refine import RECIPES, RLConfig, refine
from navplan.sources.catalog import open_source
from navplan.sources.store import store_digest, store_metadata

REPO = Path(__file__).resolve().parents[1]
MORE_IL_EVAL_EVERY = 50  # steps: the more-IL control's fixed evaluation grid


@dataclass(frozen=True)
class BenchArgs:
    """What the bench runs; every field is a `--flag` of `make bench-rl ARGS=...` / `python -m experiments.bench_rl`."""

    pretrain_steps: int = 100
    """Backbone pretraining steps (batch 32) of each run (`rl.pretrain`), the same for both branches."""
    il_steps: int = 1500
    """IL steps of each run, the same for both branches (the best val checkpoint is kept; on some runs it is
    the last, so IL had not plateaued there)."""
    recipes: tuple[str, ...] = RL_ARMS
    """The RL arms (`rl.refine.RECIPES`)."""
    rl_steps: int | None = None
    """RL steps of every recipe (default: each recipe's own)."""
    options: dict = field(default_factory=dict)
    """RLConfig fields over every recipe's (a variant benched without a new recipe)."""
    controls: bool = True
    """Run the two controls (`control_speed_scale`, `control_more_il`)."""
    more_il_scenes: str = "synthetic-train+synthetic-rl"
    """The more-IL control's demonstrations: IL's scenes plus the RL recipes' own."""
    test_limit: int | None = None
    """Only the first N synthetic-test scenes (None: all 1,200)."""
    workers: int = 2
    seeds: tuple[int, ...] = (0, 1, 2)
    out: str = "results/bench_rl"
    """Runs already finished here are not retrained, only scored again."""
    stores: str = "results/scenes"
    """Where the splits' scene stores are built once and reused: the runs' fingerprints name these paths, so
    runs of another `--out` on the same stores can be taken in with `--il-from`."""
    il_from: str | None = None
    """A folder of finished IL runs `<branch>/seed<S>` made with these IL settings (e.g. the selection study's
    `results/branches`): copied in and resumed (a no-op) instead of retrained."""
    summarise: str | None = None
    """A finished bench's output: print its `rl_summary` lines again from its `rl_arm` lines, run nothing."""
    av2: str = str(REPO / "tests" / "fixtures" / "argoverse2")
    """Consecutive real frames on which EC is measured (44 of the repository's 47 Argoverse 2 windows have
    their predecessor)."""

    def steps(self, recipe: str) -> int:
        return self.rl_steps if self.rl_steps is not None else RECIPES[recipe].get("steps", RLConfig.steps)

    def scene_draws(self, recipe: str) -> int:
        """Scenes an RL run draws (with repeats): the RL scenes the more-IL control adds to IL's."""
        config = {**RECIPES[recipe], **self.options}
        return self.steps(recipe) * config.get("scenes_per_step", RLConfig.scenes_per_step)

    def labelled_plans(self, recipe: str) -> int:
        """Plans an RL run scores: the number of labelled plans the more-IL control must at least see."""
        config = {**RECIPES[recipe], **self.options}
        spg = config.get("scenes_per_step", RLConfig.scenes_per_step)
        return self.steps(recipe) * spg * config.get("group_size", RLConfig.group_size)


def test_scores(planner: DiffusionPlanner, test, consecutive=None) -> dict:
    """v1 and v2 sub-scores on `test`, both from the one set of plans every arm row also reads; EC on
    `consecutive` (a cache of consecutive frames) when given."""
    plans = _plans(planner, test, 0.0, 0)
    v1, v2 = mean_scores(test, plans, "v1"), mean_scores(test, plans, "v2")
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


def progress(branch: str, seed: int, stage: str, started: float) -> None:
    """One stderr line per finished stage of a run: a 100-minute bench says where it is."""
    print(f"bench-rl {branch} seed {seed}: {stage} ({time.time() - started:.0f} s)", file=sys.stderr, flush=True)


STORE_VERSIONS = {
    "synthetic-train": ("v1",),
    "synthetic-rl": ("v1",),
    "synthetic-val": VERSIONS,
    "synthetic-test": VERSIONS,
}
"""The splits the bench reads and whose PDM-Closed their stores hold (RL and IL score v1 only)."""


def scene_stores(args: BenchArgs) -> dict[str, str]:
    """Each split the bench reads as a store under `--stores`, built once with both workers, instead
    of generated again (with its PDM-Closed) by pretraining, IL, each RL env and the more-IL control.
    A store made by older code is kept (its split and scorer versions are in its fingerprint), so
    finished runs, whose fingerprints name the stores, are scored again, not refused; the price: a
    generator or PDM-Closed change without a version bump is not seen until the stores are removed."""
    limits = {"synthetic-val": VAL_SCENES, "synthetic-test": args.test_limit}
    folder = Path(args.stores)
    stores = {
        split: str(
            build_store(
                split,
                folder / f"{split}-{limits.get(split) or 'all'}.npz",
                limits.get(split),
                args.workers,
                progress=False,
                versions=versions,
                same_code=False,
            )
        )
        for split, versions in STORE_VERSIONS.items()
    }
    for path in stores.values():  # a scene the generator could not build would leave a split short
        if failed := store_metadata(path).get("failed"):
            raise ValueError(f"{path}: {len(failed)} scenes could not be built, the first: {failed[0]}")
    return stores


def il_stage(args: BenchArgs, branch: str, seed: int, stores: dict[str, str], scenes) -> dict:
    """Pretraining, IL, IL's test scores, and the speed-scale control (it only reads IL's plans)."""
    folder, started = f"{args.out}/{branch}/seed{seed}", time.time()
    pretrain, il = training_configs(folder, branch, seed, args.pretrain_steps, args.il_steps, stores=stores)
    pretrain_backbone(pretrain)
    progress(branch, seed, "pretrained", started)
    if args.il_from and not os.path.exists(il.out):
        reuse_il_run(f"{args.il_from}/{branch}/seed{seed}", il)
    il_run = train_il(il)
    il_planner = DiffusionPlanner.load(f"{folder}/il/best")
    il_scores = test_scores(il_planner, scenes.test, scenes.consecutive)
    progress(branch, seed, "IL trained and scored", started)
    rows = []
    if args.controls:
        rows.append(speed_scale_row(branch, seed, il_planner, scenes.test, scenes.val))
        progress(branch, seed, "speed-scale control chosen and scored", started)
    return {"rows": rows, "started": started, "il_run": il_run, "il_scores": il_scores}


def rl_stage(args: BenchArgs, branch: str, seed: int, recipe: str, stores: dict[str, str], scenes, il: dict) -> dict:
    """One RL arm from IL's best checkpoint: its `rl_arm` row, its IL-to-RL `rl` row and its wall
    budget (the more-IL control's)."""
    folder = f"{args.out}/{branch}/seed{seed}"
    config = {**RECIPES[recipe], "steps": args.steps(recipe), **args.options}
    rl_config = RLConfig(
        **{
            **config,
            "scenes": stored(config.get("scenes", RLConfig.scenes), stores),
            "val_scenes": stored(config.get("val_scenes", RLConfig.val_scenes), stores),
        },
        init=f"{folder}/il/best",
        seed=seed,
        val_limit=VAL_SCENES,
        out=f"{folder}/rl_{recipe}",
        progress=False,
        threads=1,
    )
    rl = refine(rl_config)
    planner = DiffusionPlanner.load(f"{folder}/rl_{recipe}/best")  # best val PDMS among its evaluations
    rl_scores = test_scores(planner, scenes.test, scenes.consecutive)
    rows = [
        arm_row(branch, seed, recipe, planner, scenes.test, scenes.val, rl["wall_s"]),
        _il_to_rl_row(args, branch, seed, recipe, rl, il["il_scores"], rl_scores, il["il_run"], il["started"]),
    ]
    progress(branch, seed, f"RL {recipe} trained and scored", il["started"])
    return {"rows": rows, "rl_wall_s": rl_config.steps * seconds_per_step(rl, rl_config.steps)}


def more_il_steps(args: BenchArgs, batch_size: int) -> int:
    """The more-IL control's steps: as many labelled plans as the RL arm that scores the most."""
    plans = max((args.labelled_plans(r) for r in args.recipes), default=0)
    return max(math.ceil(plans / batch_size), 1)


def more_il_stage(
    args: BenchArgs, branch: str, seed: int, stores: dict[str, str], scenes, il: dict, rl_walls: list[float]
) -> dict:
    """IL continued from IL's checkpoint on IL's scenes and then the RL recipes' own, for as many labelled
    plans as the RL arm that scores the most (a budget in plans, not wall time: the same on any machine,
    where a wall-time budget moved its score between identical runs), evaluated every
    `MORE_IL_EVAL_EVERY` steps with its best val checkpoint kept, as every arm's is."""
    folder = f"{args.out}/{branch}/seed{seed}"
    _, il_config = training_configs(folder, branch, seed, args.pretrain_steps, args.il_steps, stores=stores)
    il_scene_count = len(open_source(il_config.scenes, il_config.train_limit))
    rl_wall = max(rl_walls, default=0.0)
    steps = more_il_steps(args, il_config.batch_size)
    more = dataclasses.replace(
        il_config,
        init=f"{folder}/il/best",
        backbone_init=None,
        scenes=stored(args.more_il_scenes, stores),
        train_limit=il_scene_count + max((args.scene_draws(r) for r in args.recipes), default=0),
        steps=steps,
        warmup_steps=min(il_config.warmup_steps, steps // 10),
        eval_every=min(MORE_IL_EVAL_EVERY, steps),
        out=f"{folder}/more_il",
    )
    more_run = train_il(more)  # IL's scenes first, then as many RL scenes as RL drew (or all it has)
    planner = DiffusionPlanner.load(f"{folder}/more_il/best")
    row = arm_row(
        branch,
        seed,
        "control_more_il",
        planner,
        scenes.test,
        scenes.val,
        more_run["wall_s"],
        steps=steps,
        rl_wall_s=round(rl_wall, 1),
    )  # its wall_s beside the RL arms' rl_wall_s: what the same labelled plans cost each
    progress(branch, seed, "more-IL control trained and scored", il["started"])
    return {"rows": [row]}


def arm_row(branch, seed, arm, planner, test, val, wall_s, scale=None, **extra) -> dict:
    """An arm's test scores at eta 0 (v1 sub-scores, v2 LK, HC, DDC, TLC, EPDMS) and eta 1 and its val PDMS,
    as fractions; `scale` eases the plans (the speed-scale control)."""
    v1, v2 = _scores(planner, test, "v1", scale), _scores(planner, test, "v2", scale)
    return {
        "bench": "rl_arm",
        "branch": branch,
        "seed": seed,
        "arm": arm,
        "pdms": v1["PDMS"],
        "pdms_eta1": _scores(planner, test, "v1", scale, eta=1.0, seed=seed)["PDMS"],
        "epdms": v2["EPDMS"],
        "val_pdms": _scores(planner, val, "v1", scale)["PDMS"],
        **{name.lower(): v1[name] for name in ("NC", "DAC", "TTC", "EP", "C")},
        **{name.lower(): v2[name] for name in ("LK", "HC", "DDC", "TLC")},
        "wall_s": round(float(wall_s), 1),
        **({"scale": scale} if scale is not None else {}),
        **extra,
    }


def speed_scale_row(branch: str, seed: int, planner: DiffusionPlanner, test, val) -> dict:
    """The IL planner's plans eased to the scale best on val (a grid over [0.6, 1.1])."""
    started = time.time()
    best = max(SCALE_GRID, key=lambda s: _scores(planner, val, "v1", s)["PDMS"])
    return arm_row(branch, seed, "control_speed_scale", planner, test, val, time.time() - started, scale=best)


def _scores(planner: DiffusionPlanner, cache, version: str, scale=None, eta: float = 0.0, seed: int = 0) -> dict:
    """Mean sub-scores of the planner's plans on `cache`, eased to `scale` (None: as planned)."""
    plans = _plans(planner, cache, eta, seed)
    if scale is not None:
        speeds = np.array([np.hypot(*cache.get(i).observation["ego_status"][4:6]) for i in range(len(cache))])
        plans = scaled_plans(plans, scale, speeds, EASING)
    return mean_scores(cache, plans, version)


_PLANS: dict = {}
_TOKENS: dict = {}


def _plans(planner: DiffusionPlanner, cache, eta: float, seed: int) -> np.ndarray:
    """The planner's plans on `cache`, made once per run for every score and scale read from them
    (keyed by the objects, kept alive: an id could be reused). The backbone runs once per set of
    its weights: IL, the RL arms (backbone frozen) and the slow branch's more-IL control (frozen
    in IL too) share it, and the slow backbone's forward is most of a planning pass."""
    key = (planner, cache, eta, seed)
    if key not in _PLANS:
        backbone = (weights_digest(planner.backbone.state_dict()), cache)
        if backbone not in _TOKENS:
            _TOKENS[backbone] = backbone_tokens_of(planner, cache)
        _PLANS[key] = planner_plans(planner, cache, eta=eta, seed=seed, tokens=_TOKENS[backbone])
    return _PLANS[key]


def _il_to_rl_row(args, branch, seed, recipe, rl, il_scores, rl_scores, il_run, started) -> dict:
    row = {
        "bench": "rl",
        "branch": branch,
        "seed": seed,
        "recipe": recipe,
        "options": args.options,
        "rl_steps": args.steps(recipe),
        "best_step": rl["best_step"],
        **({"speed_scale": round(rl["speed_scale"], 4)} if "speed_scale" in rl else {}),
    }  # a learnt scale (`speed_scale_lr`) of the best checkpoint
    for key in il_scores:
        row[f"{key}_il"], row[f"{key}_rl"] = round(100 * il_scores[key], 2), round(100 * rl_scores[key], 2)
    # wall_s: IL + RL training time as each run measured it (a finished run found in OUT keeps its own figures)
    row.update(
        {
            "wall_s": round(il_run["wall_s"] + rl["wall_s"], 1),
            "bench_s": round(time.time() - started, 1),  # since the run's IL stage began, waits for a worker included
            "plans_per_s": round(rl["plans_per_s"], 1),
            "score_share": round(rl["score_share"], 3),
            "step_budget": {key: round(value, 5) for key, value in rl.get("step_budget", {}).items()},
        }
    )
    return row


@lru_cache(maxsize=3)
def _scenes(spec: str, limit: int | None = None):
    """A worker's scene cache of `spec`, built once for all the runs it is given."""
    return scene_cache(spec, OBSERVATION, limit)


@dataclass(frozen=True)
class Scenes:
    """What a worker scores every planner on."""

    test: SceneCache
    val: SceneCache
    consecutive: SceneCache | None
    """Consecutive real frames for EC (None where the folder is absent)."""


_RUN: list = [None]  # the (branch, seed) whose backbone tokens _TOKENS holds in this worker


def stages(args: BenchArgs) -> tuple[str, ...]:
    """A run's stages in order: IL, each RL recipe, the more-IL control."""
    return ("il", *args.recipes, *(("more_il",) if args.controls else ()))


def depends_on(args: BenchArgs, stage: str) -> tuple[str, ...]:
    """The stages whose results `stage` reads: an RL recipe IL's, the more-IL control every recipe's too."""
    if stage == "il":
        return ()
    return ("il", *args.recipes) if stage == "more_il" else ("il",)


def _job(args: BenchArgs, stores: dict[str, str], branch: str, seed: int, stage: str, inputs: dict) -> dict:
    """One stage of one run in a worker; `inputs`: the results of the stages it depends on."""
    torch.set_num_threads(1)  # two workers on two cores: more threads oversubscribe them
    _PLANS.clear()  # another stage's planners: never asked for again
    if _RUN[0] != (branch, seed):  # another run's backbones too
        _TOKENS.clear()
        _RUN[0] = (branch, seed)
    scenes = Scenes(
        _scenes(stores["synthetic-test"]),
        _scenes(stores["synthetic-val"]),
        _scenes(args.av2) if Path(args.av2).exists() else None,
    )
    if stage == "il":
        return il_stage(args, branch, seed, stores, scenes)
    if stage == "more_il":
        return more_il_stage(
            args, branch, seed, stores, scenes, inputs["il"], [inputs[r]["rl_wall_s"] for r in args.recipes]
        )
    return rl_stage(args, branch, seed, stage, stores, scenes, inputs["il"])


def bench(args: BenchArgs) -> int:
    if args.summarise is not None:
        for summary in summarise_file(args.summarise):
            print(json.dumps(strict_json(summary), allow_nan=False), flush=True)
        return 0
    began = time.time()
    stores = scene_stores(args)
    stores_s = time.time() - began
    # what made the lines below: the settings, the scenes and the code (a results file is read with its source)
    print(
        json.dumps(
            {
                "bench": "rl_run",
                **strict_json(dataclasses.asdict(args)),
                "stores": {split: store_digest(path) for split, path in stores.items()},
                "code": code_identity(),
            }
        ),
        flush=True,
    )
    rl_rows: dict[tuple[str, str], list[dict]] = {}
    arm_rows: dict[str, list[dict]] = {"fast": [], "slow": []}

    def emit(row: dict) -> None:
        if row["bench"] == "rl":
            budget = row.pop("step_budget")
            rl_rows.setdefault((row["branch"], row["recipe"]), []).append(row)
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)
            # where an RL step's time goes (mean seconds per step of the run)
            step_row = {"bench": "rl_step", "branch": row["branch"], "seed": row["seed"], **budget}
            print(json.dumps(strict_json({**step_row, "recipe": row["recipe"]}), allow_nan=False), flush=True)
        else:
            arm_rows[row["branch"]].append(row)
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)

    order = stages(args)
    runs = [(branch, seed) for branch in ("slow", "fast") for seed in args.seeds]
    todo = [(branch, seed, stage) for branch, seed in runs for stage in order]
    # a free worker takes the slow runs' stages first (the longest), and later stages first (a run's
    # RL before another run's IL): 2 workers stay busy to the end on stages of 3-17 minutes
    priority = {job: (job[0] != "slow", -order.index(job[2]), job[1]) for job in todo}
    results: dict[tuple, dict] = {}
    spans: dict[tuple, list[float]] = {}  # each stage's start and end, seconds into the bench
    failed: list[tuple[str, int]] = []
    with process_pool(args.workers) as pool:
        pending: dict = {}
        while todo or pending:
            ready = [j for j in todo if all((*j[:2], d) in results for d in depends_on(args, j[2]))]
            for job in sorted(ready, key=priority.get)[: args.workers - len(pending)]:
                todo.remove(job)
                inputs = {d: results[(*job[:2], d)] for d in depends_on(args, job[2])}
                pending[pool.submit(_job, args, stores, *job, inputs)] = job
                spans[job] = [round(time.time() - began, 1)]
            if not pending:
                break
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                job = pending.pop(future)
                spans[job].append(round(time.time() - began, 1))
                if (error := future.exception()) is not None:  # said now, not after the other runs' hour of work
                    failed += [job[:2]] if job[:2] not in failed else []  # both recipes of a run can fail
                    print(f"bench-rl: the {job[0]} seed {job[1]} run failed ({job[2]}):", file=sys.stderr)
                    traceback.print_exception(error, file=sys.stderr)
                    todo = [j for j in todo if j[:2] != job[:2]]
                    continue
                results[job] = future.result()
                for row in results[job]["rows"]:
                    emit(row)
    if failed:  # the finished runs are kept in OUT: a rerun scores them again, not retrains them
        raise RuntimeError(f"bench-rl: {len(failed)} of {len(runs)} runs failed: {failed}; no summary written")
    for (branch, recipe), rows in sorted(rl_rows.items()):
        summary = summarise(branch, sorted(rows, key=lambda r: r["seed"]), args.av2)
        print(json.dumps(strict_json({**summary, "bench": "rl_recipe_summary", "recipe": recipe}), allow_nan=False))
    for branch, rows in arm_rows.items():
        print(json.dumps(strict_json(summarise_arms(branch, rows)), allow_nan=False), flush=True)
    print(json.dumps({"bench": "rl_plot", "path": str(plot_val_curves(args.out))}), flush=True)
    schedule = [{"branch": b, "seed": s, "stage": st, "start_s": a, "end_s": e} for (b, s, st), (a, e) in spans.items()]
    # the bench's own wall time against its budget (100 minutes on 2 cores), and where it went
    timing = {"wall_s": round(time.time() - began, 1), "stores_s": round(stores_s, 1), "stages": schedule}
    print(json.dumps({"bench": "rl_schedule", "workers": args.workers, **timing}), flush=True)
    return 0


def _arguments(parser) -> None:
    parser.add_argument("--pretrain-steps", type=positive_int, default=BenchArgs.pretrain_steps)
    parser.add_argument("--il-steps", type=positive_int, default=BenchArgs.il_steps, help="IL steps of each run")
    parser.add_argument(
        "--recipes", type=recipe_list, default=BenchArgs.recipes, metavar="A,B", help="the RL arms (recipe names)"
    )
    parser.add_argument("--rl-steps", type=positive_int, default=None, help="RL steps (default: each recipe's)")
    parser.add_argument(
        "--options", type=json_object, default={}, metavar="JSON", help="RLConfig fields over the recipes'"
    )
    parser.add_argument("--no-controls", dest="controls", action="store_false", help="skip the two controls")
    parser.add_argument("--more-il-scenes", default=BenchArgs.more_il_scenes, metavar="SPEC")
    parser.add_argument("--test-limit", type=positive_int, default=None, help="the first N test scenes")
    parser.add_argument("--workers", type=positive_int, default=BenchArgs.workers)
    parser.add_argument("--seeds", type=positive_int_list, default=BenchArgs.seeds, metavar="0,1,2")
    parser.add_argument("--out", default=BenchArgs.out, help="runs finished here are scored again, not retrained")
    parser.add_argument("--stores", default=BenchArgs.stores, metavar="FOLDER", help="the splits' scene stores")
    parser.add_argument(
        "--il-from", default=None, metavar="FOLDER", help="finished IL runs <branch>/seed<S> to copy in"
    )
    parser.add_argument("--av2", default=BenchArgs.av2, metavar="FOLDER", help="Argoverse 2 logs EC is measured on")
    parser.add_argument("--summarise", default=None, metavar="FILE", help="re-summarise a finished bench's output")


def recipe_list(text: str) -> tuple[str, ...]:
    names = tuple(v for v in text.split(",") if v)
    unknown = [n for n in names if n not in RECIPES]
    if not names or unknown or len(set(names)) < len(names):  # a recipe twice: two jobs on one folder
        raise argparse.ArgumentTypeError(f"expected recipe names of {sorted(RECIPES)}, got {text!r}")
    return names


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
