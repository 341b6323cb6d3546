"""The `navplan` command line."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="navplan", description="NAVSIM-faithful scoring, scenes and planners.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("score", help="score the candidates of navsim_ref_scene/1 JSON files")
    p.add_argument("files", nargs="+", help="scene files (navsim_ref_scene/1)")
    p.add_argument("--version", choices=("v1", "v2", "both"), default="both", help="PDMS (v1), EPDMS (v2) or both")
    p.add_argument("--json", action="store_true", help="one JSON object per file, laid out like *.official.json")

    p = sub.add_parser("demo", help="baselines on the embedded synthetic test split: a table per tag")
    p.add_argument("--split", default="synthetic-test", help="scene split to evaluate")
    p.add_argument("--limit", type=int, default=None, help="evaluate only the first N scenes")
    p.add_argument("--out", default="results", help="folder for the tables")

    p = sub.add_parser("generate", help="write a synthetic split as navsim_ref_scene/1 JSON files")
    p.add_argument("split", help="synthetic-train | synthetic-val | synthetic-test | synthetic-mini")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--limit", type=int, default=None, help="write only the first N scenes")

    p = sub.add_parser("bench", help="print the speed benchmarks as JSON lines")

    args = parser.parse_args(argv)
    if args.command == "score":
        from evaluation.score_files import run

        return run(args.files, args.version, args.json)
    if args.command == "demo":
        from evaluation.demo import run_demo

        return run_demo(args.split, args.limit, args.out)
    if args.command == "generate":
        from evaluation.demo import write_split

        return write_split(args.split, args.out, args.limit)
    if args.command == "bench":
        from evaluation.bench import main as bench_main

        return bench_main()
    return 2


if __name__ == "__main__":
    sys.exit(main())
