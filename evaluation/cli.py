"""The `navplan` command line: a table of commands, each with its arguments and its `run`.

Exit codes: 0 when everything was done; 1 when a file or scene failed (the rest are processed and
the reasons printed) or an output refused this run; 2 for usage errors (a bad option value, a
path or a name that does not exist). Bad input never prints a traceback; `NAVPLAN_DEBUG=1` shows one.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from typing import Callable

from navplan.envs.atomic import strict_json
from navplan.envs.data.sources import UnknownSceneError
from navplan.envs.fingerprint import OutputLocked, code_identity
from navplan.envs.object_spec import SpecError


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def json_object(text: str) -> dict:
    from navplan.rl.config_cli import parse_json

    return parse_json(text, dict, "a JSON object")


def print_json(value) -> None:
    """One line of strict JSON (NaN and inf as null)."""
    print(json.dumps(strict_json(value), allow_nan=False, default=str))


@dataclass(frozen=True)
class Command:
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# --- the user's tools -----------------------------------------------------------------------------

def _score_arguments(p):
    p.add_argument("files", nargs="+", help="scene files (navsim_ref_scene/1)")
    p.add_argument("--version", choices=("v1", "v2", "both"), default="both", help="PDMS (v1), EPDMS (v2) or both")
    p.add_argument("--json", action="store_true", help="one JSON object per file, laid out like *.official.json")


def _score(args) -> int:
    from navplan.evaluation.score_files import run

    return run(args.files, args.version, args.json)


def _scenes_argument(p, default: str | None = "synthetic-test") -> None:
    p.add_argument("--scenes", default=default, required=default is None,
                   help="split name, highway-N, a data folder (AV2, NAVSIM), JSON file or folder, .npz store, or package.module:Name")


def _benchmark_arguments(p):
    p.add_argument("--policy", required=True,
                   help="constant_velocity | human | pdm_closed | a saved planner folder | package.module:Name | a JSON composition")
    p.add_argument("--policy-kwargs", type=json_object, default=None, metavar="JSON", help="constructor arguments of the policy")
    _scenes_argument(p)
    p.add_argument("--out", default="results/benchmark.parquet", help="results parquet (tables are written beside it)")
    p.add_argument("--workers", type=positive_int, default=1, help="local worker processes")
    p.add_argument("--ray", default=None, metavar="ADDRESS", help="run the chunks on a Ray cluster (e.g. auto or ray://host:10001)")
    p.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes")
    p.add_argument("--batch-size", type=positive_int, default=32, help="scenes per policy call")
    p.add_argument("--overwrite", action="store_true", help="start over where --out holds another run's results")


def _benchmark(args) -> int:
    from navplan.evaluation.benchmark import evaluate, markdown_summary, summary

    table = evaluate(args.policy, args.scenes, args.out, args.workers, args.ray, args.limit, batch_size=args.batch_size,
                     policy_kwargs=args.policy_kwargs, overwrite=args.overwrite)
    result = summary(table)
    stem = os.path.splitext(args.out)[0]
    print(markdown_summary(result, "v1"))
    print(f"{table.num_rows} scenes, {result['invalid']} invalid; tables in {stem}.md, {stem}.csv and {stem}.json")
    return _report_failures(table)


def _report_failures(table) -> int:
    from navplan.evaluation.benchmark import failures

    failed = failures(table)
    for line in failed:
        print(f"invalid: {line}", file=sys.stderr)
    return 1 if failed else 0


def _evaluate_arguments(p):
    p.add_argument("--source", required=True, choices=("av2", "navsim", "synthetic", "highway", "json", "store"))
    p.add_argument("--path", default=None, help="data folder or file (a split name for synthetic, highway-N for highway)")
    p.add_argument("--policy", default="human", help="as benchmark's --policy")
    p.add_argument("--policy-kwargs", type=json_object, default=None, metavar="JSON")
    p.add_argument("--limit", type=positive_int, default=None)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def _evaluate(args) -> int:
    from navplan.evaluation.evaluate import run_evaluate

    return run_evaluate(args.source, args.path, args.policy, args.json, args.policy_kwargs, args.limit)


def _check_data_arguments(p):
    p.add_argument("path", help="a NAVSIM / OpenScene log folder, an AV2 folder, scene JSON files or a .npz store")
    p.add_argument("--maps", default=None, help="nuPlan map root (default: $NUPLAN_MAPS_ROOT)")
    p.add_argument("--json", action="store_true", help="the report as one JSON object")


def _check_data(args) -> int:
    from navplan.evaluation.check_data import run_check_data

    return run_check_data(args.path, args.maps, args.json)


def _generate_arguments(p):
    p.add_argument("split", help="synthetic-train | synthetic-val | synthetic-test | synthetic-rl | synthetic-mini")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--limit", type=positive_int, default=None, help="write only the first N scenes")


def _generate(args) -> int:
    from navplan.evaluation.demo import write_split

    return write_split(args.split, args.out, args.limit)


def _render_arguments(p):
    _scenes_argument(p)
    p.add_argument("--token", default=None, help="scene token (default: the first scene)")
    p.add_argument("--plan", nargs="+", default=["constant_velocity"], help="constant_velocity | human | pdm_closed | none (one or more)")
    p.add_argument("--version", choices=("v1", "v2"), default="v1")
    p.add_argument("--out", default="results/scene.png", help="PNG path")


def _render(args) -> int:
    from navplan.evaluation.render import run_render

    return run_render(args.scenes, args.token, args.plan, args.out, args.version)


def _build_store_arguments(p):
    p.add_argument("scenes", help="split name, highway-N, a data folder, a navsim_ref_scene/1 JSON file or folder, or package.module:Name")
    p.add_argument("--out", required=True, help="store path (.npz)")
    p.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes")
    p.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--overwrite", action="store_true", help="start over where --out holds another source's store or parts")


def _build_store(args) -> int:
    from navplan.evaluation.build_store import run_build_store

    return run_build_store(args.scenes, args.out, args.limit, args.workers, args.overwrite)


def _analyze_arguments(p):
    p.add_argument("fast", help="saved planner folder (e.g. results/il/fast/best)")
    p.add_argument("slow", help="saved planner folder")
    p.add_argument("--split", default="synthetic-val")
    p.add_argument("--limit", type=positive_int, default=None)
    p.add_argument("--out", default="results/analysis")
    p.add_argument("--sae-sweep", action="store_true", help="also the SAE sweep over use_raw_mse x cross_weight (sae_sweep.json)")


def _analyze(args) -> int:
    from navplan.evaluation.analyze import run_analysis

    result = run_analysis(args.fast, args.slow, args.split, args.out, args.limit, sae_sweep=args.sae_sweep)
    print_json({k: result[k] for k in ("scenes", "pdms", "backbone", "decision")})
    return 0


def _train_il_arguments(p):
    from navplan.rl.config_cli import add_config_arguments
    from navplan.rl.imitation import ILConfig

    add_config_arguments(p, ILConfig)
    p.add_argument("--overwrite", action="store_true", help="start over where --out holds another config's run")


def _config(build: Callable):
    """A training config from the options; a field it refuses is a usage error."""
    try:
        return build()
    except (TypeError, ValueError) as error:
        raise SpecError(str(error)) from None


def _train_il(args) -> int:
    from navplan.rl.config_cli import config_from_args
    from navplan.rl.imitation import ILConfig, train_il

    print_json(train_il(_config(lambda: config_from_args(ILConfig, args)), overwrite=args.overwrite))
    return 0


def _train_rl_arguments(p):
    from navplan.rl.config_cli import add_config_arguments
    from navplan.rl.refine import RECIPES, RLConfig

    add_config_arguments(p, RLConfig)
    p.add_argument("--recipe", choices=sorted(RECIPES), default="recogdrive",
                   help="named settings the other options override (evaluated-plan: the recipe that raised val PDMS here)")
    p.add_argument("--overwrite", action="store_true", help="start over where --out holds another config's run")


def rl_config_from_args(args):
    """The `--recipe`'s settings, then every option given on the command line over them."""
    from navplan.rl.config_cli import values_from_args
    from navplan.rl.refine import RECIPES, RLConfig

    return RLConfig(**{**RECIPES[args.recipe], **values_from_args(RLConfig, args)})


def _train_rl(args) -> int:
    from navplan.rl.refine import refine

    print_json(refine(_config(lambda: rl_config_from_args(args)), overwrite=args.overwrite))
    return 0


# --- the paper's studies and the benches ------------------------------------------------------------

def _demo_arguments(p):
    p.add_argument("--out", default="results", help="output folder (summary.json, report.md, plots)")
    p.add_argument("--quick", action="store_true", help="the same pipeline at tiny sizes (a few minutes; part of make test)")
    p.add_argument("--rl", action="store_true", help="also RL-refine both branches at the size make bench-rl measures (~12 more minutes)")
    p.add_argument("--publish", action="store_true", help="then copy summary.json and two plots to docs/demo/ and rewrite the README table")
    p.add_argument("--baselines", action="store_true", help="only the rule-based baselines, a table per tag (--split, --limit)")
    p.add_argument("--split", default="synthetic-test", help="with --baselines: scene split to evaluate")
    p.add_argument("--limit", type=positive_int, default=None, help="with --baselines: evaluate only the first N scenes")


def _demo(args) -> int:
    if args.baselines:
        from navplan.evaluation.demo import run_demo

        return run_demo(args.split, args.limit, args.out)
    from navplan.evaluation.pipeline import markdown_report, publish, run_pipeline

    print(markdown_report(run_pipeline(args.out, quick=args.quick, rl=args.rl)))
    if args.publish:
        publish(args.out)
    return 0


def _pairs(planners: list[str], command: str) -> list[tuple[str, str]]:
    if len(planners) % 2:
        raise SpecError(f"{command} needs FAST SLOW pairs: an even number of planner folders")
    return list(zip(planners[::2], planners[1::2]))


def _behaviour_arguments(p):
    p.add_argument("planners", nargs="+", help="FAST SLOW [FAST SLOW ...]: one pair of saved branch folders per seed")
    p.add_argument("--split", default="synthetic-test")
    p.add_argument("--out", default="results/behaviour.json")


def _behaviour(args) -> int:
    from navplan.evaluation.behavior_study import run_behaviour

    result = run_behaviour(_pairs(args.planners, "behaviour"), args.split, args.out)
    print_json({k: result[k] for k in ("scenes", "seeds", "pdms", "decisive_wins")})
    return 0


def _select_arguments(p):
    p.add_argument("planners", nargs="+", help="FAST SLOW [FAST SLOW ...]: one pair of saved branch folders per seed")
    p.add_argument("--out", default="results/selection.json", help="the aggregate; per-seed tables beside it")
    p.add_argument("--scorer-epochs", type=positive_int, default=30)
    p.add_argument("--train-limit", type=positive_int, default=None, help="scorer training scenes (default: all of synthetic-train)")
    p.add_argument("--eval-limit", type=positive_int, default=None, help="val / test scenes (default: all)")


def _select(args) -> int:
    from navplan.selection.experiment import run_study

    result = run_study(_pairs(args.planners, "select"), args.out, args.scorer_epochs, train_limit=args.train_limit, eval_limit=args.eval_limit)
    for row in result["rows"]:
        print(f"{row['method']:>24}  PDMS {100 * row['PDMS']:.1f} +- {100 * row['spread']:.1f}")
    print_json(result["checks"])
    return 0


def _intervention_arguments(p):
    p.add_argument("fast", help="saved fast planner folder")
    p.add_argument("slow", help="saved slow planner folder")
    p.add_argument("--out", default="results/intervention")
    p.add_argument("--il-steps", type=positive_int, default=200, help="IL steps of each of the four heads")
    p.add_argument("--workers", type=positive_int, default=2)


def _intervention(args) -> int:
    from navplan.evaluation.intervention import run_intervention

    for row in run_intervention(args.fast, args.slow, args.out, il_steps=args.il_steps, workers=args.workers)["rows"]:
        print_json(row)
    return 0


def _gates_arguments(p):
    p.add_argument("fast", nargs="?")
    p.add_argument("slow", nargs="?")
    p.add_argument("--out", default="results/gating.json")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--aggregate", nargs="+", default=None, metavar="FILE",
                   help="instead: the table over seeds (mean +- spread) from finished gating files, written to --out")


def _gates(args) -> int:
    from navplan.evaluation.gating_study import aggregate_gating, run_gating

    if args.aggregate:
        for row in aggregate_gating(args.aggregate, args.out)["rows"]:
            print(f"{row['method']:>32}  PDMS {100 * row['PDMS']:.1f} +- {100 * row['spread']:.1f}  ({' / '.join(f'{100 * v:.1f}' for v in row['per_seed'])})")
        return 0
    if args.fast is None or args.slow is None:
        raise SpecError("gates needs FAST SLOW planner folders (or --aggregate FILE ...)")
    for row in run_gating(args.fast, args.slow, args.out, args.seed)["rows"]:
        print(f"{row['method']:>32}  PDMS {100 * row['PDMS']:.1f}")
    return 0


def _controls_arguments(p):
    p.add_argument("planners", nargs="*", help="BACKBONE=FOLDER (backbone: resnet, vit, vector_small, vector_large)")
    p.add_argument("--train", action="store_true", help="first train the ViT and small scene-vector planners into results/controls")
    p.add_argument("--out", default="results/oracle_controls.json")


def _controls(args) -> int:
    from navplan.evaluation.backbone_controls import run_controls, train_controls

    if any("=" not in item for item in args.planners):
        raise SpecError(f"controls takes BACKBONE=FOLDER items, got {args.planners}")
    planners = dict(item.split("=", 1) for item in args.planners)
    if args.train:
        planners.update(train_controls())
    result = run_controls(planners, args.out)
    print_json({"single": result["single"], "mean_gain": result["mean_gain"]})
    return 0


def _speed_scale_arguments(p):
    p.add_argument("planners", nargs="+", help="saved planner folders")
    p.add_argument("--scenes", nargs="+", default=["synthetic-val"], help="scene sources (e.g. synthetic-val synthetic-train)")
    p.add_argument("--scales", default=None, help="comma-separated speed scales (default 0.7 to 1.1)")
    p.add_argument("--choose-on", default=None, metavar="SOURCE", help="also: the scale best on this source, measured on the others")
    p.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes of each source")
    p.add_argument("--v2", action="store_true", help="also score v2: each row gains HC (history comfort) and EPDMS")
    p.add_argument("--decel-limit", type=float, default=0.0, metavar="M_S2",
                   help="ease the change of pace in within this many m/s² (the plan never brakes harder than it did); 0: positions x s")
    p.add_argument("--out", default="results/speed_scale.json", help="JSON (the plot is written beside it as .png)")


def _speed_scale(args) -> int:
    from navplan.evaluation.speed_scale import SCALES, run_speed_scale

    try:
        scales = SCALES if args.scales is None else [float(v) for v in args.scales.split(",")]
    except ValueError:
        raise SpecError(f"--scales must be comma-separated numbers, got {args.scales!r}") from None
    result = run_speed_scale(args.planners, args.scenes, scales, args.out, args.limit, args.choose_on, args.v2, args.decel_limit)
    for sweep in result["sweeps"]:
        print_json({k: sweep[k] for k in ("planner", "scenes", "n", "best_scale", "gain_at_best")})
    for row in result.get("calibrated", []):
        print_json({"calibrated_on": args.choose_on, **row})
    return 0


def _bench(args) -> int:
    from navplan.evaluation.bench import main as bench_main

    return bench_main()


COMMANDS: dict[str, Command] = {
    "score": Command("score the candidates of navsim_ref_scene/1 JSON files", _score_arguments, _score),
    "benchmark": Command("evaluate any policy scene by scene into parquet (resumable), with summary tables", _benchmark_arguments, _benchmark),
    "evaluate": Command("mean v1 / v2 sub-scores of a policy over a --source / --path (benchmark with a table)", _evaluate_arguments, _evaluate),
    "check-data": Command("what a data folder holds: logs, frames, maps found and missing, scenes that would load", _check_data_arguments,
                          _check_data),
    "generate": Command("write a synthetic split as navsim_ref_scene/1 JSON files", _generate_arguments, _generate),
    "render": Command("write a bird's-eye PNG of a scene with baseline plans, their rollouts and scores", _render_arguments, _render),
    "build-store": Command("write scenes to one checksummed .npz scene store", _build_store_arguments, _build_store),
    "analyze": Command("CKA, CCA, Shared-Unique SAE and win counts between two saved planners, with plots", _analyze_arguments, _analyze),
    "train-il": Command("imitation learning of a diffusion planner (resumes from its checkpoint)", _train_il_arguments, _train_il),
    "train-rl": Command("RL refinement of a planner's head with PDMS (DiffGRPO; resumes from its checkpoint)", _train_rl_arguments, _train_rl),
    "demo": Command("the whole pipeline on the embedded synthetic splits; writes results/ and prints the main table", _demo_arguments, _demo),
    "behaviour": Command("RQ2 over seeds: per-scene advantage, decisive wins by family, behaviour statistics", _behaviour_arguments, _behaviour),
    "select": Command("the RQ3 selection table (branches, Best-of-n, oracles, HybridDrive, DualDrive) over seeds", _select_arguments, _select),
    "gates": Command("the gating table: SAE-energy rules and learned gates against the oracle", _gates_arguments, _gates),
    "intervention": Command("the intervention study: IL heads on SAE latents of both branches (shared / + unique)", _intervention_arguments,
                            _intervention),
    "controls": Command("oracle Best-of-2 for every pair of planners, within vs across backbone families", _controls_arguments, _controls),
    "speed-scale": Command("PDMS of saved planners' plans driven slower or faster: how much caution buys", _speed_scale_arguments, _speed_scale),
    "bench": Command("print the speed benchmarks as JSON lines", lambda p: None, _bench),
}
USAGE_ERRORS = (SpecError, FileNotFoundError, UnknownSceneError)
"""Arguments that name nothing that exists (a policy, a path, a scene token) or a config that cannot
be built: exit 2, like argparse's own usage errors."""
INPUT_ERRORS = (ValueError, KeyError, TypeError, OSError, OutputLocked)
"""Bad files, scenes or outputs held by another run, each raised with a message that names it: exit 1."""


class _Version(argparse.Action):
    """`--version`: the package version and commit, looked up only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help="show the version and commit, then exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        identity = code_identity()
        print(f"navplan {identity['navplan']} (commit {identity['commit'] or 'unknown'})")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="navplan", description="NAVSIM-faithful scoring, scenes and planners.")
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, command in COMMANDS.items():
        command.arguments(sub.add_parser(name, help=command.help, description=command.help))
    return parser


def main(argv: list[str] | None = None) -> int:
    if "" not in sys.path and os.getcwd() not in sys.path:  # the console script, as `python -m` would: a user's package:Name imports
        sys.path.append(os.getcwd())                         # from the folder it runs in (spawned workers inherit sys.path)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # argparse: usage errors (2), --help and --version (0)
        return int(exit_.code or 0)
    try:
        return COMMANDS[args.command].run(args)
    except USAGE_ERRORS as error:
        return _fail(args.command, error, 2)
    except INPUT_ERRORS as error:
        return _fail(args.command, error, 1)


def _fail(command: str, error: Exception, code: int) -> int:
    if os.environ.get("NAVPLAN_DEBUG"):
        raise error
    print(f"navplan {command}: error: {error}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
