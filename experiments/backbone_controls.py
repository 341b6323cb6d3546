"""Oracle controls across backbones (the paper's RQ3 control): is the Best-of-2 gain of two
planners a property of complementary representations, or would any two planners do? Every pair
of the given planners gets its cross-model oracle Best-of-2 on synthetic-test and its gain over the
better member; pairs within a backbone family are compared with pairs across families.

`train_controls` trains the two extra planners this needs beside the branches, each as `make
bench-rl` trains a branch: a ViT on the BEV raster (image family, like the fast ResNet) and the
small scene-vector transformer (vector family, like the slow branch). The ViT is also the single
planner RQ3's selection table holds its wrappers against (`rq3_selection --control`).
"""

from __future__ import annotations

import itertools
import sys

import numpy as np

from navplan.core.atomic import write_json
from navplan.core.object_spec import SpecError
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.cli.commands import Command, positive_int, print_json, run_command
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.branch_training import training_configs
from navplan.rl.imitation import train_il
from navplan.rl.pretrain import pretrain_backbone
from navplan.scoring.scorer import score_many

FAMILIES = {"resnet": "image", "vit": "image", "vector_small": "vector", "vector_large": "vector"}
CONTROL_BRANCH = {"vit": "fast", "vector_small": "slow"}  # whose observation and IL rule a control takes


def train_controls(
    out: str = "results/controls",
    steps: int = 1500,
    seed: int = 0,
    threads: int = 1,
    pretrain_steps: int = 100,
    backbones: tuple[str, ...] = ("vit", "vector_small"),
) -> dict[str, str]:
    """Train each control planner as `make bench-rl` trains a branch (`navplan.rl.branch_training.training_configs`):
    the ViT as the fast branch, the small scene-vector transformer as the slow one. Returns
    {backbone: saved folder}; finished runs are reused."""
    folders = {}
    for backbone in backbones:
        pretrain, il = training_configs(
            f"{out}/{backbone}", CONTROL_BRANCH[backbone], seed, pretrain_steps, steps, backbone, threads
        )
        pretrain_backbone(pretrain)
        train_il(il)
        folders[backbone] = f"{il.out}/best"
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
        "--train", action="store_true", help="first train the controls (pretraining, then IL) into --controls-out"
    )
    parser.add_argument("--controls-out", default="results/controls", help="where --train puts the controls")
    parser.add_argument("--backbones", nargs="+", choices=sorted(CONTROL_BRANCH), default=sorted(CONTROL_BRANCH))
    parser.add_argument("--seed", type=int, default=0, help="the controls' training seed")
    parser.add_argument("--threads", type=positive_int, default=1)
    parser.add_argument("--out", default="results/oracle_controls.json")


def _run(args) -> int:
    if any("=" not in item for item in args.planners):
        raise SpecError(f"backbone_controls takes BACKBONE=FOLDER items, got {args.planners}")
    planners = dict(item.split("=", 1) for item in args.planners)
    if args.train:
        backbones = tuple(args.backbones)
        trained = train_controls(args.controls_out, seed=args.seed, threads=args.threads, backbones=backbones)
        print_json({"trained": trained})
        planners.update(trained)
    if len(planners) < 2:
        if args.train:
            return 0  # training only: no pair to compare
        raise SpecError(
            f"backbone_controls compares pairs: it needs two BACKBONE=FOLDER items or --train, got {args.planners}"
        )
    result = run_controls(planners, args.out)
    print_json({"single": result["single"], "mean_gain": result["mean_gain"]})
    return 0


COMMAND = Command("oracle Best-of-2 for every pair of planners, within vs across backbone families", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.backbone_controls")


if __name__ == "__main__":
    sys.exit(main())
