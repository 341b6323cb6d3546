"""`navplan train-il`, `train-rl` and `train-scorer`: the trainers of `rl` and `selection` on the
command line, one `--field` per config field (`config_arguments`), resumable where the trainer is."""

from __future__ import annotations

import dataclasses

from navplan.core.object_spec import SpecError
from navplan.evaluation.cli.commands import (
    Command,
    add_scenes_argument,
    config_or_usage_error,
    positive_int,
    print_json,
)


def _train_il_arguments(parser) -> None:
    from navplan.evaluation.cli.config_arguments import add_config_arguments
    from navplan.rl.imitation import ILConfig

    add_config_arguments(parser, ILConfig)
    parser.add_argument("--overwrite", action="store_true", help="start over where --out holds another config's run")


def _train_il(args) -> int:
    from navplan.evaluation.cli.config_arguments import config_from_args
    from navplan.rl.imitation import ILConfig, train_il

    print_json(train_il(config_or_usage_error(lambda: config_from_args(ILConfig, args)), overwrite=args.overwrite))
    return 0


def _train_rl_arguments(parser) -> None:
    from navplan.evaluation.cli.config_arguments import add_config_arguments
    from navplan.rl.refine import RECIPES, RLConfig

    add_config_arguments(parser, RLConfig)
    parser.add_argument(
        "--recipe",
        choices=sorted(RECIPES),
        default="recogdrive",
        help="named settings the other options override (evaluated-plan: the recipe that raised val PDMS here)",
    )
    parser.add_argument("--overwrite", action="store_true", help="start over where --out holds another config's run")


def rl_config_from_args(args):
    """The `--recipe`'s settings, then every option given on the command line over them."""
    from navplan.evaluation.cli.config_arguments import values_from_args
    from navplan.rl.refine import RECIPES, RLConfig

    return RLConfig(**{**RECIPES[args.recipe], **values_from_args(RLConfig, args)})


def _train_rl(args) -> int:
    from navplan.rl.refine import refine

    print_json(refine(config_or_usage_error(lambda: rl_config_from_args(args)), overwrite=args.overwrite))
    return 0


def _train_scorer_arguments(parser) -> None:
    parser.add_argument(
        "branches", nargs="+", help="two or more policies (saved planner folders, built-in names, package.module:Name)"
    )
    add_scenes_argument(parser, default="synthetic-train")
    parser.add_argument(
        "--eval-scenes", default="synthetic-val", metavar="SPEC", help="scenes the scorer's quality is reported on"
    )
    parser.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes of each")
    parser.add_argument(
        "--perturbations", type=int, default=6, help="random perturbations of the branches' plans per scene"
    )
    parser.add_argument("--epochs", type=positive_int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/scorer", help="scorer folder (HybridDrive / DualDrive load it)")


def _train_scorer(args) -> int:
    from navplan.envs.scene_cache import scene_cache
    from navplan.evaluation.policy_spec import resolve_policy
    from navplan.policies.base import shared_observation_config
    from navplan.selection.scorer import ScorerConfig
    from navplan.selection.train_scorer import ScorerTrainConfig, build_dataset, scorer_quality, train_scorer

    if len(args.branches) < 2:
        raise SpecError("train-scorer needs at least two branches: the scorer learns to choose between their plans")
    branches = [resolve_policy(spec) for spec in args.branches]
    shared = shared_observation_config([*branches])
    observation = {**({} if shared is None else dataclasses.asdict(shared)), "bev": True}
    data = build_dataset(branches, scene_cache(args.scenes, observation, args.limit), args.perturbations, args.seed)
    scorer = train_scorer(data, ScorerTrainConfig(epochs=args.epochs, seed=args.seed, out=args.out), ScorerConfig())
    quality = scorer_quality(
        scorer,
        build_dataset(
            branches, scene_cache(args.eval_scenes, observation, args.limit), args.perturbations, args.seed + 1
        ),
    )
    print_json({"out": args.out, "train_scenes": int(len(data["plans"])), "eval_scenes": args.eval_scenes, **quality})
    return 0


TRAIN_IL = Command(
    "imitation learning of a diffusion planner (resumes from its checkpoint)", _train_il_arguments, _train_il
)
TRAIN_RL = Command(
    "RL refinement of a planner's head with PDMS (DiffGRPO; resumes from its checkpoint)",
    _train_rl_arguments,
    _train_rl,
)
TRAIN_SCORER = Command(
    "train the trajectory scorer HybridDrive and DualDrive choose with, on the branches' plans",
    _train_scorer_arguments,
    _train_scorer,
)
