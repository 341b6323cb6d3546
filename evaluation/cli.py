"""The `navplan` command line."""

from __future__ import annotations

import argparse
import json
import sys


def rl_config_from_args(args):
    """The `--recipe`'s settings, then every option given on the command line over them."""
    from navplan.rl.config_cli import values_from_args
    from navplan.rl.refine import RECIPES, RLConfig

    return RLConfig(**{**RECIPES[args.recipe], **values_from_args(RLConfig, args)})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="navplan", description="NAVSIM-faithful scoring, scenes and planners.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("score", help="score the candidates of navsim_ref_scene/1 JSON files")
    p.add_argument("files", nargs="+", help="scene files (navsim_ref_scene/1)")
    p.add_argument("--version", choices=("v1", "v2", "both"), default="both", help="PDMS (v1), EPDMS (v2) or both")
    p.add_argument("--json", action="store_true", help="one JSON object per file, laid out like *.official.json")

    p = sub.add_parser("demo", help="the whole pipeline on the embedded synthetic splits: train both branches (IL, RL), the scorer, "
                                     "evaluate every system and the baselines, analyses; writes results/ and prints the main table")
    p.add_argument("--out", default="results", help="output folder (summary.json, report.md, plots)")
    p.add_argument("--quick", action="store_true", help="the same pipeline at tiny sizes (about a minute; part of make test)")
    p.add_argument("--publish", action="store_true", help="then copy summary.json and two plots to docs/demo/ and rewrite the README table")
    p.add_argument("--baselines", action="store_true", help="only the rule-based baselines, a table per tag (--split, --limit)")
    p.add_argument("--split", default="synthetic-test", help="with --baselines: scene split to evaluate")
    p.add_argument("--limit", type=int, default=None, help="with --baselines: evaluate only the first N scenes")

    p = sub.add_parser("generate", help="write a synthetic split as navsim_ref_scene/1 JSON files")
    p.add_argument("split", help="synthetic-train | synthetic-val | synthetic-test | synthetic-rl | synthetic-mini")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--limit", type=int, default=None, help="write only the first N scenes")

    p = sub.add_parser("render", help="write a bird's-eye PNG of a scene, a baseline's plan and its rollout")
    p.add_argument("--scenes", default="synthetic-test", help="split name, highway-N, JSON file/folder or .npz store")
    p.add_argument("--token", default=None, help="scene token (default: the first scene)")
    p.add_argument("--plan", default="constant_velocity", choices=("constant_velocity", "human", "pdm_closed", "none"))
    p.add_argument("--version", choices=("v1", "v2"), default="v1")
    p.add_argument("--out", default="results/scene.png", help="PNG path")

    p = sub.add_parser("build-store", help="write scenes to one checksummed .npz scene store")
    p.add_argument("scenes", help="split name, highway-N, or a navsim_ref_scene/1 JSON file or folder")
    p.add_argument("--out", required=True, help="store path (.npz)")
    p.add_argument("--limit", type=int, default=None, help="only the first N scenes")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")

    p = sub.add_parser("evaluate", help="mean v1 / v2 sub-scores of a rule-based policy over a scene source")
    p.add_argument("--source", required=True, choices=("av2", "navsim", "synthetic", "highway", "json", "store"))
    p.add_argument("--path", default=None, help="data folder or file (a split name for synthetic, highway-N for highway)")
    p.add_argument("--policy", default="human", choices=("human", "constant_velocity", "pdm_closed"))
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")

    p = sub.add_parser("benchmark", help="evaluate a policy scene by scene into parquet (resumable), with summary tables")
    p.add_argument("--policy", required=True, help="constant_velocity | human | pdm_closed | a saved planner folder")
    p.add_argument("--scenes", default="synthetic-test", help="split name, highway-N, data folder, JSON or .npz store")
    p.add_argument("--out", default="results/benchmark.parquet", help="results parquet (tables are written beside it)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--ray", default=None, metavar="ADDRESS", help="run the chunks on a Ray cluster (e.g. auto or ray://host:10001)")
    p.add_argument("--limit", type=int, default=None, help="only the first N scenes")

    p = sub.add_parser("analyze", help="CKA, CCA, Shared-Unique SAE and win counts between two saved planners, with plots")
    p.add_argument("fast", help="saved planner folder (e.g. results/il/fast/best)")
    p.add_argument("slow", help="saved planner folder")
    p.add_argument("--split", default="synthetic-val")
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--out", default="results/analysis")
    p.add_argument("--sae-sweep", action="store_true", help="also the SAE sweep over use_raw_mse x cross_weight (sae_sweep.json)")

    p = sub.add_parser("behaviour", help="RQ2 over seeds: per-scene advantage, decisive wins by family, behaviour statistics")
    p.add_argument("planners", nargs="+", help="FAST SLOW [FAST SLOW ...]: one pair of saved branch folders per seed")
    p.add_argument("--split", default="synthetic-test")
    p.add_argument("--out", default="results/behaviour.json")

    p = sub.add_parser("select", help="the RQ3 selection table (branches, Best-of-n, oracles, HybridDrive, DualDrive) over seeds")
    p.add_argument("planners", nargs="+", help="FAST SLOW [FAST SLOW ...]: one pair of saved branch folders per seed")
    p.add_argument("--out", default="results/selection.json", help="the aggregate; per-seed tables beside it")
    p.add_argument("--scorer-epochs", type=int, default=30)
    p.add_argument("--train-limit", type=int, default=None, help="scorer training scenes (default: all of synthetic-train)")
    p.add_argument("--eval-limit", type=int, default=None, help="val / test scenes (default: all)")

    p = sub.add_parser("gates", help="the gating table: SAE-energy rules and learned gates against the oracle, for two saved planners")
    p.add_argument("fast", nargs="?")
    p.add_argument("slow", nargs="?")
    p.add_argument("--out", default="results/gating.json")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--aggregate", nargs="+", default=None, metavar="FILE",
                   help="instead: the table over seeds (mean +- spread) from finished gating files, written to --out")

    p = sub.add_parser("controls", help="oracle Best-of-2 for every pair of planners, within vs across backbone families")
    p.add_argument("planners", nargs="*", help="BACKBONE=FOLDER (backbone: resnet, vit, vector_small, vector_large)")
    p.add_argument("--train", action="store_true", help="first train the ViT and small scene-vector planners into results/controls")
    p.add_argument("--out", default="results/oracle_controls.json")

    p = sub.add_parser("speed-scale", help="PDMS of saved planners' plans driven slower or faster (positions x s): how much caution buys")
    p.add_argument("planners", nargs="+", help="saved planner folders")
    p.add_argument("--scenes", nargs="+", default=["synthetic-val"], help="scene sources (e.g. synthetic-val synthetic-train)")
    p.add_argument("--scales", default=None, help="comma-separated speed scales (default 0.7 to 1.1)")
    p.add_argument("--choose-on", default=None, metavar="SOURCE", help="also: the scale best on this source, measured on the others")
    p.add_argument("--limit", type=int, default=None, help="only the first N scenes of each source")
    p.add_argument("--v2", action="store_true", help="also score v2: each row gains HC (history comfort) and EPDMS")
    p.add_argument("--decel-limit", type=float, default=0.0, metavar="M_S2",
                   help="ease the change of pace in within this many m/s² (the plan never brakes harder than it did); 0: positions x s")
    p.add_argument("--out", default="results/speed_scale.json", help="JSON (the plot is written beside it as .png)")

    from navplan.rl.config_cli import add_config_arguments
    from navplan.rl.imitation import ILConfig
    from navplan.rl.refine import RLConfig

    p = sub.add_parser("train-il", help="imitation learning of a diffusion planner (resumes from its checkpoint)")
    add_config_arguments(p, ILConfig)
    p = sub.add_parser("train-rl", help="RL refinement of a planner's head with PDMS (DiffGRPO; resumes from its checkpoint)")
    add_config_arguments(p, RLConfig)
    from navplan.rl.refine import RECIPES

    p.add_argument("--recipe", choices=sorted(RECIPES), default="recogdrive",
                   help="named settings the other options override (evaluated-plan: the recipe that raised val PDMS here)")

    p = sub.add_parser("bench", help="print the speed benchmarks as JSON lines")

    args = parser.parse_args(argv)
    if args.command == "score":
        from navplan.evaluation.score_files import run

        return run(args.files, args.version, args.json)
    if args.command == "demo":
        if args.baselines:
            from navplan.evaluation.demo import run_demo

            return run_demo(args.split, args.limit, args.out)
        from navplan.evaluation.pipeline import markdown_report, publish, run_pipeline

        print(markdown_report(run_pipeline(args.out, quick=args.quick)))
        if args.publish:
            publish(args.out)
        return 0
    if args.command == "generate":
        from navplan.evaluation.demo import write_split

        return write_split(args.split, args.out, args.limit)
    if args.command == "render":
        from navplan.evaluation.render import run_render

        return run_render(args.scenes, args.token, args.plan, args.out, args.version)
    if args.command == "build-store":
        from navplan.evaluation.build_store import run_build_store

        return run_build_store(args.scenes, args.out, args.limit, args.workers)
    if args.command == "evaluate":
        from navplan.evaluation.evaluate import run_evaluate

        return run_evaluate(args.source, args.path, args.policy, args.json)
    if args.command == "select":
        from navplan.selection.experiment import run_study

        if len(args.planners) % 2:
            parser.error("select needs FAST SLOW pairs: an even number of planner folders")
        pairs = list(zip(args.planners[::2], args.planners[1::2]))
        result = run_study(pairs, args.out, args.scorer_epochs, train_limit=args.train_limit, eval_limit=args.eval_limit)
        for row in result["rows"]:
            print(f"{row['method']:>24}  PDMS {100 * row['PDMS']:.1f} +- {100 * row['spread']:.1f}")
        print(json.dumps(result["checks"]))
        return 0
    if args.command == "gates":
        from navplan.evaluation.gating_study import aggregate_gating, run_gating

        if args.aggregate:
            for row in aggregate_gating(args.aggregate, args.out)["rows"]:
                print(f"{row['method']:>32}  PDMS {100 * row['PDMS']:.1f} +- {100 * row['spread']:.1f}  ({' / '.join(f'{100 * v:.1f}' for v in row['per_seed'])})")
            return 0
        if args.fast is None or args.slow is None:
            parser.error("gates needs FAST SLOW planner folders (or --aggregate FILE ...)")
        for row in run_gating(args.fast, args.slow, args.out, args.seed)["rows"]:
            print(f"{row['method']:>32}  PDMS {100 * row['PDMS']:.1f}")
        return 0
    if args.command == "controls":
        from navplan.evaluation.backbone_controls import run_controls, train_controls

        planners = dict(item.split("=", 1) for item in args.planners)
        if args.train:
            planners.update(train_controls())
        result = run_controls(planners, args.out)
        print(json.dumps({"single": result["single"], "mean_gain": result["mean_gain"]}))
        return 0
    if args.command == "analyze":
        from navplan.evaluation.analyze import run_analysis

        result = run_analysis(args.fast, args.slow, args.split, args.out, args.limit, sae_sweep=args.sae_sweep)
        print(json.dumps({k: result[k] for k in ("scenes", "pdms", "backbone", "decision")}, default=float))
        return 0
    if args.command == "behaviour":
        from navplan.evaluation.behavior_study import run_behaviour

        if len(args.planners) % 2:
            parser.error("behaviour needs FAST SLOW pairs: an even number of planner folders")
        result = run_behaviour(list(zip(args.planners[::2], args.planners[1::2])), args.split, args.out)
        print(json.dumps({k: result[k] for k in ("scenes", "seeds", "pdms", "decisive_wins")}))
        return 0
    if args.command == "speed-scale":
        from navplan.evaluation.speed_scale import SCALES, run_speed_scale

        try:
            scales = SCALES if args.scales is None else [float(v) for v in args.scales.split(",")]
        except ValueError:
            parser.error(f"--scales must be comma-separated numbers, got {args.scales!r}")
        result = run_speed_scale(args.planners, args.scenes, scales, args.out, args.limit, args.choose_on, args.v2, args.decel_limit)
        for sweep in result["sweeps"]:
            print(json.dumps({k: sweep[k] for k in ("planner", "scenes", "n", "best_scale", "gain_at_best")}))
        for row in result.get("calibrated", []):
            print(json.dumps({"calibrated_on": args.choose_on, **row}))
        return 0
    if args.command == "benchmark":
        from navplan.evaluation.benchmark import run_benchmark

        return run_benchmark(args.policy, args.scenes, args.out, args.workers, args.ray, args.limit)
    if args.command in ("train-il", "train-rl"):
        from navplan.rl.config_cli import config_from_args

        if args.command == "train-il":
            from navplan.rl.imitation import train_il

            result = train_il(config_from_args(ILConfig, args))
        else:
            from navplan.rl.refine import refine

            result = refine(rl_config_from_args(args))
        print(json.dumps(result, default=str))
        return 0
    if args.command == "bench":
        from navplan.evaluation.bench import main as bench_main

        return bench_main()
    return 2


if __name__ == "__main__":
    sys.exit(main())
