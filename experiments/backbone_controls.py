"""Oracle controls across backbones (the paper's RQ3 control): is the Best-of-2 gain of two
planners a property of complementary representations, or would any two planners do? Every pair
of the given planners gets its cross-model oracle Best-of-2 on synthetic-test and its gain over the
better member; pairs within a backbone family are compared with pairs across families.

`train_controls` trains the two extra demo-size planners this needs beside the branches: a ViT on
the BEV raster (image family, like the fast ResNet) and the small scene-vector transformer (vector
family, like the slow branch).
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

from navplan.envs.atomic import write_json
from navplan.envs.object_spec import SpecError
from navplan.envs.scene_cache import scene_cache
from navplan.envs.scoring.scorer import score_many
from navplan.evaluation.commands import Command, print_json, run_command
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.imitation import ILConfig, train_il

FAMILIES = {"resnet": "image", "vit": "image", "vector_small": "vector", "vector_large": "vector"}


def train_controls(out: str = "results/controls", steps: int = 1500, seed: int = 0, threads: int = 1) -> dict[str, str]:
    """IL-train the ViT and the small scene-vector planners; returns {backbone: saved folder}."""
    folders = {}
    for backbone, branch in (("vit", "fast"), ("vector_small", "slow")):
        folder = Path(out) / backbone
        if not (folder / "summary.json").exists():
            train_il(
                ILConfig(
                    branch=branch,
                    backbone=backbone,
                    steps=steps,
                    val_limit=120,
                    eval_every=250,
                    seed=seed,
                    threads=threads,
                    out=str(folder),
                    progress=False,
                )
            )
        folders[backbone] = str(folder / "best")
    return folders


def run_controls(planners: dict[str, str], out: str = "results/oracle_controls.json", limit: int | None = None) -> dict:
    """planners: {backbone name (a key of FAMILIES): saved planner folder}."""
    unknown = set(planners) - set(FAMILIES)
    if unknown:
        raise ValueError(f"unknown backbone family for {sorted(unknown)}; known: {sorted(FAMILIES)}")
    cache = scene_cache("synthetic-test", OBSERVATION, limit)
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    pdms = {}
    for name, folder in planners.items():
        planner = DiffusionPlanner.load(folder)
        plans = planner.plan_in_batches(obs)
        pdms[name] = np.array(
            [r.PDMS[0] for r in score_many([(e.cache, p[None]) for e, p in zip(entries, plans, strict=False)], "v1")]
        )
    pairs = []
    for a, b in itertools.combinations(planners, 2):
        oracle = float(np.maximum(pdms[a], pdms[b]).mean())
        better = max(pdms[a].mean(), pdms[b].mean())
        pairs.append(
            {
                "pair": [a, b],
                "within_family": FAMILIES[a] == FAMILIES[b],
                "oracle_best_of_2": oracle,
                "gain_over_better": float(oracle - better),
                "disagreement": float(np.mean(np.abs(pdms[a] - pdms[b]) > 0.2)),
            }
        )
    summary = {
        kind: float(np.mean([p["gain_over_better"] for p in pairs if p["within_family"] == (kind == "within")]))
        for kind in ("within", "across")
        if any(p["within_family"] == (kind == "within") for p in pairs)
    }
    result = {
        "single": {k: float(v.mean()) for k, v in pdms.items()},
        "pairs": pairs,
        "mean_gain": summary,
        "scenes": len(entries),
    }
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument(
        "planners", nargs="*", help="BACKBONE=FOLDER (backbone: resnet, vit, vector_small, vector_large)"
    )
    parser.add_argument(
        "--train", action="store_true", help="first train the ViT and small scene-vector planners into results/controls"
    )
    parser.add_argument("--out", default="results/oracle_controls.json")


def _run(args) -> int:
    if any("=" not in item for item in args.planners):
        raise SpecError(f"backbone_controls takes BACKBONE=FOLDER items, got {args.planners}")
    planners = dict(item.split("=", 1) for item in args.planners)
    if args.train:
        planners.update(train_controls())
    result = run_controls(planners, args.out)
    print_json({"single": result["single"], "mean_gain": result["mean_gain"]})
    return 0


COMMAND = Command("oracle Best-of-2 for every pair of planners, within vs across backbone families", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.backbone_controls")


if __name__ == "__main__":
    sys.exit(main())
