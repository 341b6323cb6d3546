"""The demo pipeline (`navplan demo --quick`): train both branches (IL, then a few RL steps), train
the trajectory scorer and choose DualDrive's gamma on validation, evaluate the baselines and every
system on the test split with the benchmark runner, run the representation analyses, and write
`results/summary.json` (one entry per system: PDMS, EPDMS and every sub-score as fractions, plus
the wall time and each stage's time), a markdown report and plots.

`--quick` uses tiny sizes so it runs inside `make test`; its numbers show the plumbing, not the
method. The full-size run is `make bench-rl` plus `navplan select` for now (see the open issue).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from envs.atomic import atomic_path
from evaluation import plots
from evaluation.analyze import run_analysis
from evaluation.benchmark import NAVSIM_V1_TABLE, NAVSIM_V2_TABLE, evaluate, summary
from evaluation.sae import SAEConfig
from policies.base import stack_observations
from policies.branches import OBSERVATION
from policies.planner import DiffusionPlanner
from rl.data import scene_cache
from rl.imitation import ILConfig, train_il
from rl.refine import RLConfig, refine
from selection.experiment import run_selection

QUICK = {"scenes": 24, "il_steps": 40, "rl_steps": 3, "head": {"width": 32, "depth": 2, "heads": 2, "mlp_hidden": 64}}


def run_pipeline(out: str = "results", quick: bool = True) -> dict:
    if not quick:
        raise NotImplementedError("the full-size demo pipeline is not written yet; use --quick, make bench-rl and navplan select")
    size = QUICK
    root = Path(out)
    started = time.time()
    stages: dict[str, float] = {}

    def stage(name: str, fn):
        t = time.time()
        value = fn()
        stages[name] = round(time.time() - t, 2)
        return value

    branches = {}
    for name in ("fast", "slow"):
        folder = root / "demo" / name
        stage(f"il_{name}", lambda: train_il(ILConfig(branch=name, head_overrides=size["head"], freeze_backbone=name == "slow",
                                                      train_limit=4 * size["scenes"], val_limit=size["scenes"], steps=size["il_steps"],
                                                      batch_size=16, eval_every=size["il_steps"], out=str(folder / "il"), progress=False)))
        branches[name] = str(folder / "il" / "best")
    stage("rl_fast", lambda: refine(RLConfig(init=branches["fast"], scene_limit=4 * size["scenes"], val_limit=size["scenes"], steps=size["rl_steps"],
                                             scenes_per_step=2, group_size=4, eval_every=size["rl_steps"], out=str(root / "demo" / "fast_rl"),
                                             progress=False)))
    selection = stage("selection", lambda: run_selection(branches["fast"], branches["slow"], out=str(root / "selection.json"),
                                                         train_limit=2 * size["scenes"], eval_limit=size["scenes"], scorer_epochs=2))
    scorer = str(root / "scorer")
    gamma = next(r["gamma"] for r in selection["rows"] if r["method"] == "dualdrive")
    systems = {"human": "human", "constant_velocity": "constant_velocity", "pdm_closed": "pdm_closed", "fast": branches["fast"],
               "fast_rl": str(root / "demo" / "fast_rl" / "best"), "slow": branches["slow"],
               "hybriddrive": json.dumps({"hybrid": [branches["fast"], branches["slow"]], "scorer": scorer}),
               "dualdrive": json.dumps({"dual": [branches["fast"], branches["slow"]], "scorer": scorer, "gamma": gamma})}
    if not Path(systems["fast_rl"]).exists():
        del systems["fast_rl"]
    results = {}
    for name, spec in systems.items():
        table = stage(f"evaluate_{name}", lambda: evaluate(spec, "synthetic-test", root / "demo" / f"{name}.parquet", limit=size["scenes"],
                                                          progress=False))
        means = summary(table)["all"]
        results[name] = {**{n: means[f"{n}_v1"] for n in NAVSIM_V1_TABLE}, **{n: means[f"{n}_v2"] for n in NAVSIM_V2_TABLE if n not in NAVSIM_V1_TABLE}}
    stage("analysis", lambda: run_analysis(branches["fast"], branches["slow"], "synthetic-val", str(root / "analysis"), limit=size["scenes"],
                                           sae=SAEConfig(epochs=20, hidden=32)))
    cache = scene_cache("synthetic-test", OBSERVATION, 4)
    planners = {n: DiffusionPlanner.load(branches[n]) for n in ("fast", "slow")}
    cases = []
    for i in range(4):
        entry = cache.get(i)
        obs = stack_observations([entry.observation])
        cases.append({"cache": entry.cache, "plans": {n: p.plan(obs)[0] for n, p in planners.items()}, "title": entry.token})
    stage("plots", lambda: plots.case_gallery(cases, root / "gallery.png"))
    report = {"systems": results, "wall_s": round(time.time() - started, 1), "stages": stages, "quick": quick, "scenes": size["scenes"]}
    with atomic_path(root / "summary.json") as tmp:
        tmp.write_text(json.dumps(report, indent=1))
    with atomic_path(root / "report.md") as tmp:
        tmp.write_text(markdown_report(report))
    return report


def markdown_report(report: dict) -> str:
    names = ("NC", "DAC", "DDC", "EP", "TTC", "C", "PDMS", "EPDMS")
    lines = [f"# navplan demo ({'quick' if report['quick'] else 'full'}, {report['scenes']} test scenes, {report['wall_s']} s)", "",
             "| system | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for system, row in report["systems"].items():
        lines.append(f"| {system} | " + " | ".join(f"{100 * row[n]:.1f}" for n in names) + " |")
    lines += ["", "Stages (s): " + ", ".join(f"{k} {v}" for k, v in report["stages"].items()), "", "![cases](gallery.png)",
              "![CKA](analysis/cka.png)"]
    return "\n".join(lines) + "\n"
