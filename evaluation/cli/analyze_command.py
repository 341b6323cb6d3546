"""`navplan analyze FAST SLOW --scenes S`: the representation analyses of two saved planners
(`evaluation.analyze`, imported when the command runs: torch is loaded only then)."""

from __future__ import annotations

from navplan.evaluation.cli.commands import Command, add_scenes_argument, positive_int, print_json


def _arguments(parser) -> None:
    parser.add_argument("fast", help="saved planner folder (e.g. results/il/fast/best)")
    parser.add_argument("slow", help="saved planner folder")
    add_scenes_argument(parser, default="synthetic-val")
    parser.add_argument("--limit", type=positive_int, default=None)
    parser.add_argument("--out", default="results/analysis")
    parser.add_argument(
        "--permutations", type=positive_int, default=200, help="shuffled pairings in each statistic's null"
    )
    parser.add_argument(
        "--sae-sweep", action="store_true", help="also the SAE sweep over use_raw_mse x cross_weight (sae_sweep.json)"
    )


def _run(args) -> int:
    from navplan.evaluation.analyze import run_analysis

    result = run_analysis(
        args.fast,
        args.slow,
        args.scenes,
        args.out,
        args.limit,
        sae_sweep=args.sae_sweep,
        permutations=args.permutations,
    )
    print_json({k: result[k] for k in ("scenes", "pdms", "backbone", "decision")})
    return 0


COMMAND = Command("CKA, CCA, Shared-Unique SAE and win counts between two saved planners, with plots", _arguments, _run)
