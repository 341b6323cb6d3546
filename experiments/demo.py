"""The demo pipeline (`make demo` = `python -m experiments.demo`; `--quick` at tiny sizes inside
`make test`): train both branches by imitation, refine both by RL on PDMS, train the trajectory
scorer and choose DualDrive's gamma on validation, evaluate the baselines and every system on the
test split with the benchmark runner, run the representation analyses (the intervention study runs on
its own: `python -m experiments.rq2_intervention`, too long for the demo's 20 minutes),
and write to the output folder:

- `summary.json`: one entry per system (PDMS, EPDMS and every sub-score as fractions), the wall
  time and each stage's time, the selection table, the analyses' headline numbers;
- `report.md`: the main table and the stage times; plots `gallery.png`, `dualdrive.png`,
  `analysis/cka.png`, `analysis/cca.png`, `analysis/tsne_decision.png`.

Independent work (the two branches' IL and RL, the systems' evaluations)
runs in two worker processes of one torch thread each, the CI machine's two cores. Each RL run
keeps the IL planner when RL does not raise its validation PDMS (model selection on val only).
`--quick` numbers show the plumbing, not the method.
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch

from experiments.rq3_selection import run_selection
from experiments.stage_progress import StageProgress
from navplan.core.atomic import atomic_path, write_json
from navplan.core.fingerprint import code_identity, start_over_if_foreign
from navplan.core.processes import process_pool
from navplan.data.synthetic import SPLIT_VERSION, split_size
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation import plots
from navplan.evaluation.analyze import run_analysis
from navplan.evaluation.benchmark import NAVSIM_V1_TABLE, NAVSIM_V2_TABLE, evaluate, summary
from navplan.evaluation.build_store import build_store
from navplan.evaluation.cli.commands import Command, run_command
from navplan.evaluation.sae import SAEConfig
from navplan.evaluation.selection_tables import aggregate_selection
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.imitation import ILConfig, train_il
from navplan.rl.pretrain import PretrainConfig, pretrain_backbone
from navplan.rl.refine import RECIPES, RLConfig, refine
from navplan.scoring.metric_table import score_names

TINY_HEAD = {"width": 32, "depth": 2, "heads": 2, "mlp_hidden": 64}
TABLE_COLUMNS = score_names("v1") + ("EPDMS",)
BRANCHES = ("fast", "slow")


@dataclass(frozen=True)
class DemoSize:
    """How much of each stage the demo runs (scene counts: None = the whole split)."""

    train_scenes: int | None
    val_scenes: int | None
    test_scenes: int | None
    pretrain_steps: int
    """Backbone pretraining steps (batch `PRETRAIN_BATCH`), the same for both branches (`rl.pretrain`)."""
    il_steps: dict
    """Per branch: IL optimiser steps (batch 64, warm-up + cosine); equal budgets make the branches' comparison fair."""
    selection_train_scenes: int | None
    """Train scenes the selection scorer learns from (its candidates are planned and scored on each)."""
    rl_steps: int
    """RL steps per branch (the `evaluated-plan` recipe); 0: no RL stage (the full demo's default)."""
    rl_scenes_per_step: int
    rl_group_size: int
    scorer_epochs: int
    sae_epochs: int
    workers: int
    expected_s: dict
    """Seconds each stage took in the last measured run on 2 cores: the progress line's ETA."""
    head: dict = field(default_factory=dict)
    """DiT head overrides of the `cpu` preset."""


PRETRAIN_STEPS = 50  # batch 32: the slow backbone's step costs ~4 s on one core, the fast one's ~0.2 s
PRETRAIN_BATCH = 32
IL_STEPS = 450
QUICK = DemoSize(
    train_scenes=96,
    val_scenes=24,
    test_scenes=24,
    pretrain_steps=3,
    il_steps={"fast": 40, "slow": 40},
    selection_train_scenes=None,
    rl_steps=3,
    rl_scenes_per_step=2,
    rl_group_size=4,
    scorer_epochs=2,
    sae_epochs=20,
    workers=1,
    head=TINY_HEAD,
    expected_s={"scenes": 4, "train": 48, "select_evaluate_analyze": 27, "evaluate_selectors": 2, "plots": 2},
)
FULL = DemoSize(
    train_scenes=None,
    val_scenes=120,
    test_scenes=None,
    pretrain_steps=PRETRAIN_STEPS,
    il_steps={"fast": IL_STEPS, "slow": IL_STEPS},
    selection_train_scenes=600,
    rl_steps=0,
    rl_scenes_per_step=16,
    rl_group_size=16,
    scorer_epochs=5,
    sae_epochs=300,
    workers=2,
    expected_s={"scenes": 77, "train": 396, "select_evaluate_analyze": 216, "evaluate_selectors": 97, "plots": 2},
)
RL_STEPS = RECIPES["evaluated-plan"][
    "steps"
]  # `make demo ARGS=--rl`: RL at the size `make bench-rl` measures (the recipe's 150 steps)
RL_EXPECTED_S = 760


def _run_all(jobs: list[tuple[Callable, tuple]], workers: int) -> list:
    """Run (function, args) jobs in `workers` spawned processes that die with this one (in this one when
    workers == 1)."""
    if workers <= 1:
        return [fn(*args) for fn, args in jobs]
    with process_pool(workers) as pool:
        return [f.result() for f in [pool.submit(fn, *args) for fn, args in jobs]]


def _il(name: str, size: DemoSize, folder: Path, stores: dict[str, str]) -> dict:
    return start_over_if_foreign(
        train_il,
        ILConfig(
            branch=name,
            head_overrides=size.head,
            freeze_backbone=name == "slow",
            backbone_init=str(folder / "pretrain"),
            scenes=stores["train"],
            val_scenes=stores["val"],
            steps=size.il_steps[name],
            eval_every=max(1, size.il_steps[name] // 4),
            threads=1,
            out=str(folder / "il"),
            progress=False,
        ),
    )


def _branch(name: str, size: DemoSize, folder: Path, stores: dict[str, str]) -> tuple[dict, dict | None]:
    """Backbone pretraining, IL from it, then (with `rl_steps`) RL from IL's best checkpoint: one
    branch's training, in one worker."""
    _pretrain(name, size, folder, stores)
    return _il(name, size, folder, stores), _rl(size, folder, stores) if size.rl_steps > 0 else None


def _pretrain(name: str, size: DemoSize, folder: Path, stores: dict[str, str]) -> dict:
    return start_over_if_foreign(
        pretrain_backbone,
        PretrainConfig(
            branch=name,
            scenes=stores["train"],
            steps=size.pretrain_steps,
            batch_size=PRETRAIN_BATCH,
            threads=1,
            out=str(folder / "pretrain"),
            progress=False,
        ),
    )


def _rl(size: DemoSize, folder: Path, stores: dict[str, str]) -> dict:
    """RL with the `evaluated-plan` recipe, the one `make bench-rl` measures, at the demo's sizes; on the
    recipe's own scenes (`synthetic-rl`, which IL never imitated), not the train store."""
    sizes = {
        "steps": size.rl_steps,
        "scenes_per_step": size.rl_scenes_per_step,
        "group_size": size.rl_group_size,
        "eval_every": max(1, min(RECIPES["evaluated-plan"]["eval_every"], size.rl_steps // 2)),
    }  # at least twice a run
    return start_over_if_foreign(
        refine,
        RLConfig(
            **{**RECIPES["evaluated-plan"], **sizes},
            init=str(folder / "il" / "best"),
            scene_limit=size.train_scenes,
            val_scenes=stores["val"],
            threads=1,
            out=str(folder / "rl"),
            progress=False,
        ),
    )


def _evaluate_system(spec: str, scenes: str, parquet: Path, threads: int = 1) -> dict:
    """Mean sub-scores on the scenes; EC is NaN (null in summary.json) where no scene has its previous frame in
    the source
    (the synthetic splits hold single frames), and EPDMS is then weighed without it, as NAVSIM does.
    One torch thread per worker: two workers of two spinning OpenMP threads each on two cores ran
    HybridDrive's evaluation 15 times slower."""
    torch.set_num_threads(threads)
    means = summary(start_over_if_foreign(evaluate, spec, scenes, parquet, progress=False))["all"]
    return {
        **{n: means[f"{n}_v1"] for n in NAVSIM_V1_TABLE},
        **{n: means[f"{n}_v2"] for n in NAVSIM_V2_TABLE if n not in NAVSIM_V1_TABLE},
    }


def _timed(fn, *args):
    start = time.time()
    return fn(*args), round(time.time() - start, 1)


def _evaluate_then_analyze(
    systems: dict[str, str],
    scenes: str,
    work: Path,
    branches: dict[str, str],
    analysis_out: Path,
    val_scenes: str,
    sae: SAEConfig,
    threads: int,
) -> tuple[dict, float, dict, float]:
    """The systems without a scorer on the test store (a branch whose RL run was not kept is its IL
    planner: evaluated once), then the RQ1 analyses on val: one worker's share of the demo."""
    start = time.time()
    by_spec = {}
    for name, spec in systems.items():
        if spec not in by_spec:
            by_spec[spec] = _evaluate_system(spec, scenes, work / f"{name}.parquet", threads)
    evaluated = round(time.time() - start, 1)
    analysis, analysis_s = _timed(
        run_analysis, branches["fast"], branches["slow"], val_scenes, str(analysis_out), None, sae, threads
    )
    return {name: by_spec[spec] for name, spec in systems.items()}, evaluated, analysis, analysis_s


def _training_steps(work: Path, size: DemoSize) -> str:
    """What the training runs' logs have reached: "fast IL 450/900, slow RL 20/150"."""
    parts = []
    for name in ("fast", "slow"):
        for kind, total in (("il", size.il_steps[name]), ("rl", size.rl_steps)):
            if total == 0:  # no RL asked for: an older run's log there is not this run's
                continue
            log = work / name / kind / "log.csv"
            try:
                with open(log, newline="") as handle:
                    steps = [row["step"] for row in csv.DictReader(handle)]
            except (OSError, KeyError, csv.Error):
                continue
            if steps:
                parts.append(f"{name} {kind.upper()} {int(float(steps[-1]))}/{total}")
    return ", ".join(parts)


def demo_size(quick: bool, rl: bool) -> DemoSize:
    """The quick or the full sizes; `rl` adds RL at the recipe's benchmarked size to the full demo."""
    size = QUICK if quick else FULL
    if rl and not quick:
        size = replace(
            size, rl_steps=RL_STEPS, expected_s={**size.expected_s, "train": size.expected_s["train"] + RL_EXPECTED_S}
        )
    return size


class Stages:
    """The demo's stages, each timed and shown as it runs."""

    def __init__(self, size: DemoSize, quick: bool):
        self.seconds: dict[str, float] = {}
        self.progress = StageProgress("demo quick" if quick else "demo", size.expected_s, every=10 if quick else 30)

    def run(self, name: str, fn, report: Callable[[], str] = lambda: ""):
        started = time.time()
        with self.progress.stage(name, report):
            value = fn()
        self.seconds[name] = round(time.time() - started, 1)
        return value


def scene_stores(work: Path, size: DemoSize) -> dict[str, str]:
    """Each split generated once with its PDM-Closed, for every stage and worker that reads it (train is
    scored by v1 alone: the scorer's labels)."""
    limits = {"train": size.train_scenes, "val": size.val_scenes, "test": size.test_scenes}
    cached = {"train": ("v1",), "val": ("v1", "v2"), "test": ("v1", "v2")}
    stores = {split: str(work / f"synthetic-{split}.npz") for split in limits}
    for split in limits:
        start_over_if_foreign(
            build_store,
            f"synthetic-{split}",
            stores[split],
            limits[split],
            size.workers,
            progress=False,
            versions=cached[split],
        )
    return stores


def kept_branches(work: Path, trained: list) -> tuple[dict, dict[str, str]]:
    """Per branch its training summary and the planner the demo keeps: RL's where RL beat IL on val
    (the same val scenes, the IL best as its start), else IL's."""
    training, branches = {}, {}
    for name, (il_summary, rl_summary) in zip(BRANCHES, trained, strict=True):
        training[name] = {"il_val_pdms": il_summary["best_val_pdms"], "il_wall_s": round(il_summary["wall_s"], 1)}
        improved = rl_summary is not None and rl_summary["best_val"] > il_summary["best_val_pdms"]
        branches[name] = str(work / name / ("rl" if improved else "il") / "best")
        if rl_summary is not None:
            training[name].update(
                rl_val_pdms=rl_summary["best_val"], rl_wall_s=round(rl_summary["wall_s"], 1), rl_kept=bool(improved)
            )
    return training, branches


def plain_systems(work: Path, branches: dict[str, str], size: DemoSize) -> dict[str, str]:
    """The systems that need no learned scorer: the rule-based ones and the branches (with RL: the IL
    planner too)."""
    plain = {"human": "human", "constant_velocity": "constant_velocity", "pdm_closed": "pdm_closed"}
    for name in BRANCHES:
        if size.rl_steps > 0:
            plain[f"{name}_il"] = str(work / name / "il" / "best")
        plain[name] = branches[name]
    return plain


def selectors(branches: dict[str, str], scorer: str, gamma: float) -> dict[str, str]:
    """HybridDrive and DualDrive over the kept branches, as policy specs."""
    pair = [branches["fast"], branches["slow"]]
    return {
        "hybriddrive": json.dumps({"hybrid": pair, "scorer": scorer}),
        "dualdrive": json.dumps({"dual": pair, "scorer": scorer, "gamma": gamma}),
    }


def summary_report(results, stages: Stages, jobs_s, quick, size, training, gamma, selection, analysis, started) -> dict:
    """summary.json: every system's scores, where the time went, and the selection and analysis headlines."""
    return {
        "systems": results,
        "wall_s": round(time.time() - started, 1),
        "stages": stages.seconds,
        "jobs_s": jobs_s,
        "quick": quick,
        "test_scenes": size.test_scenes or split_size("synthetic-test"),
        "split_version": SPLIT_VERSION,
        "code": code_identity(),
        "training": training,
        "gamma": gamma,
        "selection": {r["method"]: r["PDMS"] for r in selection["rows"]},
        "dualdrive_slow_share": selection["rows"][-1]["slow_share"],
        "analysis": {
            "cka_backbone": analysis["backbone"]["cka"],
            "cka_decision": analysis["decision"]["cka"],
            "sae_r2_cross_over_shared": analysis["sae_decision"]["r2_cross_x"]
            / max(analysis["sae_decision"]["r2_shared_x"], 1e-9),
        },
    }


def run_pipeline(out: str = "results", quick: bool = True, rl: bool = False) -> dict:
    """The demo: scene stores, both branches trained (the quick demo always runs a few RL steps, to
    exercise them), the selection scorer beside the benchmark and analyses of the other systems, the
    selectors benchmarked, plots and the summary. `rl` adds RL at the recipe's benchmarked size."""
    size, root = demo_size(quick, rl), Path(out)
    work, started, stages = root / "demo", time.time(), Stages(size, quick)
    stores = stages.run("scenes", lambda: scene_stores(work, size))
    trained = stages.run(
        "train",
        lambda: _run_all([(_branch, (n, size, work / n, stores)) for n in BRANCHES], size.workers),
        lambda: _training_steps(work, size),
    )
    training, branches = kept_branches(work, trained)
    threads = 1 if size.workers > 1 else 2
    sae = SAEConfig(epochs=size.sae_epochs, **({"hidden": 32} if quick else {}))
    plain = plain_systems(work, branches, size)
    selection_args = (branches["fast"], branches["slow"], str(root / "selection_seed0.json"), 0)
    selection_args += (size.selection_train_scenes, size.scorer_epochs, threads, None, None, stores)
    (selection, selection_s), (plain_results, plain_s, analysis, analysis_s) = stages.run(
        "select_evaluate_analyze",  # the scorer's training beside the systems that need none, then the analyses
        lambda: _run_all(
            [
                (_timed, (run_selection, *selection_args)),
                (
                    _evaluate_then_analyze,
                    (plain, stores["test"], work, branches, root / "analysis", stores["val"], sae, threads),
                ),
            ],
            size.workers,
        ),
    )
    write_json(root / "selection.json", aggregate_selection([selection]))  # the RQ3 layout (one seed: spread 0)
    gamma = next(r["gamma"] for r in selection["rows"] if r["method"] == "dualdrive")
    composed = selectors(branches, str(root / "scorer"), gamma)
    jobs = [
        (_evaluate_system, (spec, stores["test"], work / f"{name}.parquet", threads)) for name, spec in composed.items()
    ]
    scored = stages.run("evaluate_selectors", lambda: _run_all(jobs, size.workers))
    results = {**plain_results, **dict(zip(composed, scored, strict=True))}
    stages.run("plots", lambda: _plots(root, branches, selection))
    jobs_s = {"selection": selection_s, "evaluate_plain": plain_s, "analysis": analysis_s}
    report = summary_report(results, stages, jobs_s, quick, size, training, gamma, selection, analysis, started)
    write_json(root / "summary.json", report)  # strict JSON: an undefined score (EC here) is null, not NaN
    with atomic_path(root / "report.md") as tmp:
        tmp.write_text(markdown_report(report))
    return report


def _plots(root: Path, branches: dict[str, str], selection: dict) -> None:
    cache = scene_cache("synthetic-test", OBSERVATION, 8)
    planners = {n: DiffusionPlanner.load(branches[n]) for n in ("fast", "slow")}
    cases = []
    for i in range(8):
        entry = cache.get(i)
        obs = stack_observations([entry.observation])
        cases.append(
            {"cache": entry.cache, "plans": {n: p.plan(obs)[0] for n, p in planners.items()}, "title": entry.token}
        )
    plots.case_gallery(cases, root / "gallery.png")
    sweep = selection["dualdrive_sweep"]
    plots.dualdrive_tradeoff(
        [r["fast_share"] for r in sweep],
        [r["PDMS"] for r in sweep],
        [r["mean_ms"] for r in sweep],
        root / "dualdrive.png",
    )


def markdown_table(report: dict) -> str:
    """The main table: one row per system, NAVSIM's columns in %."""
    lines = ["| system | " + " | ".join(TABLE_COLUMNS) + " |", "|---|" + "---|" * len(TABLE_COLUMNS)]
    for system, row in report["systems"].items():
        lines.append(f"| {system} | " + " | ".join(f"{100 * row[n]:.1f}" for n in TABLE_COLUMNS) + " |")
    return "\n".join(lines)


def markdown_report(report: dict) -> str:
    lines = [
        f"# navplan demo ({'quick' if report['quick'] else 'full'}, synthetic-test, {report['wall_s']} s)",
        "",
        markdown_table(report),
        "",
        "Stages (s): " + ", ".join(f"{k} {v}" for k, v in report["stages"].items()),
        "",
        "Training (val PDMS): "
        + ", ".join(
            f"{n} IL {100 * t['il_val_pdms']:.1f}"
            + (
                f" / RL {100 * t['rl_val_pdms']:.1f} ({'RL kept' if t['rl_kept'] else 'IL kept'})"
                if "rl_val_pdms" in t
                else " (no RL: make demo ARGS=--rl)"
            )
            for n, t in report["training"].items()
        ),
        "",
        "Selection (PDMS %): " + ", ".join(f"{k} {100 * v:.1f}" for k, v in report["selection"].items()),
        "",
        "![cases](gallery.png)",
        "![DualDrive](dualdrive.png)",
        "![CKA](analysis/cka.png)",
    ]
    return "\n".join(lines) + "\n"


README_START, README_END = "<!-- demo-table:start -->", "<!-- demo-table:end -->"


def publish(results: str | Path, readme: str | Path = "README.md", docs: str | Path = "docs/demo") -> None:
    """Copy the demo's summary and two plots into `docs` and rewrite the README's table between its
    markers, so the README shows what the last full `make demo` measured."""
    results, docs, readme = Path(results), Path(docs), Path(readme)
    report = json.loads((results / "summary.json").read_text())
    docs.mkdir(parents=True, exist_ok=True)
    for name in ("gallery.png", "dualdrive.png"):
        shutil.copyfile(results / name, docs / name)
    write_json(docs / "summary.json", report)
    text = readme.read_text()
    if README_START not in text or README_END not in text:
        raise ValueError(f"{readme} has no {README_START} ... {README_END} block for the demo table")
    head, rest = text.split(README_START, 1)
    _, tail = rest.split(README_END, 1)
    with atomic_path(readme) as tmp:
        tmp.write_text(f"{head}{README_START}\n{markdown_table(report)}\n{README_END}{tail}")


def _arguments(parser) -> None:
    parser.add_argument("--out", default="results", help="output folder (summary.json, report.md, plots)")
    parser.add_argument(
        "--quick", action="store_true", help="the same pipeline at tiny sizes (a few minutes; part of make test)"
    )
    parser.add_argument(
        "--rl",
        action="store_true",
        help="also RL-refine both branches at the size make bench-rl measures (150 steps)",
    )
    parser.add_argument(
        "--publish",
        action="store_true",
        help="then copy summary.json and two plots to docs/demo/ and rewrite the README table",
    )


def _run(args) -> int:
    print(markdown_report(run_pipeline(args.out, quick=args.quick, rl=args.rl)))
    if args.publish:
        publish(args.out)
    return 0


COMMAND = Command(
    "the whole pipeline on the embedded synthetic splits; writes results/ and prints the main table", _arguments, _run
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.demo")


if __name__ == "__main__":
    sys.exit(main())
