"""Does backbone pretraining help? The demo's IL run of each branch from its pretrained backbone
against the same IL run (same seed, steps and data) from a random backbone, scored on val and test.

    python -m experiments.pretrain_ablation results/demo --out docs/results/pretrain_ablation_2026-12-21.json
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from navplan.core.atomic import write_json
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.cli.commands import Command, print_json, run_command
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.data import evaluate_planner
from navplan.rl.imitation import ILConfig, train_il


def ablate(demo: str, branches: tuple[str, ...], out: str) -> dict:
    """For each branch: the demo's pretrained IL run and its twin from a random backbone (trained
    here under `<demo>/<branch>/il_random`), their val PDMS and their test PDMS on the demo's stores."""
    root = Path(demo)
    result = {"demo": demo, "branches": {}}
    for branch in branches:
        if not (root / branch / "il" / "summary.json").exists():
            raise FileNotFoundError(f"{root / branch / 'il'}: no finished IL run of a demo here (run make demo first)")
        fields = {f.name for f in dataclasses.fields(ILConfig)}
        config = ILConfig(
            **{k: v for k, v in json.loads((root / branch / "il" / "config.json").read_text()).items() if k in fields}
        )
        twin = dataclasses.replace(
            config, backbone_init=None, out=str(root / branch / "il_random"), progress=False, threads=2
        )  # two threads: the same math, sooner
        runs = {"pretrained": json.loads((root / branch / "il" / "summary.json").read_text()), "random": train_il(twin)}
        test = scene_cache(str(root / "synthetic-test.npz"), OBSERVATION)
        entry = {}
        for name, folder in (("pretrained", root / branch / "il" / "best"), ("random", Path(twin.out) / "best")):
            entry[name] = {
                "val_pdms": runs[name]["best_val_pdms"],
                "test_pdms": evaluate_planner(DiffusionPlanner.load(folder), test)["PDMS"],
            }
        entry["steps"], entry["seed"] = config.steps, config.seed
        result["branches"][branch] = entry
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument("demo", help="a full demo's work folder (results/demo)")
    parser.add_argument("--branches", nargs="+", default=["fast", "slow"])
    parser.add_argument("--out", default="results/pretrain_ablation.json")


COMMAND = Command(
    "IL from the pretrained backbone against IL from a random one, same seed and budget",
    _arguments,
    lambda args: print_json(ablate(args.demo, tuple(args.branches), args.out)) or 0,
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.pretrain_ablation")


if __name__ == "__main__":
    sys.exit(main())
