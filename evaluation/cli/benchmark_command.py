"""`navplan benchmark` (alias `evaluate`): any policy on any scenes, the means as NAVSIM's v1 and v2
tables (or one JSON object), and with `--out` the per-scene rows kept as resumable parquet with the
summary tables beside it (`evaluation.benchmark.evaluate`)."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from navplan.core.atomic import strict_json, write_json
from navplan.core.object_spec import SpecError
from navplan.evaluation.benchmark import NAVSIM_V1_TABLE, evaluate, failures, markdown_summary, summary
from navplan.evaluation.cli.commands import (
    Command,
    add_scenes_argument,
    add_traffic_agents_argument,
    json_object,
    positive_int,
)
from navplan.evaluation.policy_spec import policy_label
from navplan.evaluation.two_stage_benchmark import markdown_two_stage, two_stage_summary
from navplan.scoring.metric_table import score_names
from navplan.scoring.two_stage import read_mapping
from navplan.sources.catalog import open_source, source_kind

V2_ONLY = tuple(name for name in score_names("v2") if name not in NAVSIM_V1_TABLE)


def _arguments(parser) -> None:
    parser.add_argument(
        "--policy",
        required=True,
        help="constant_velocity | human | pdm_closed | a saved planner folder | package.module:Name | a JSON "
        "composition",
    )
    parser.add_argument(
        "--policy-kwargs", type=json_object, default=None, metavar="JSON", help="constructor arguments of the policy"
    )
    add_scenes_argument(parser)
    parser.add_argument(
        "--out",
        default=None,
        metavar="FILE.parquet",
        help="keep the per-scene rows here (resumable; .md / .csv / .json tables beside it); default: only "
        "print the means",
    )
    parser.add_argument("--workers", type=positive_int, default=1, help="local worker processes")
    parser.add_argument(
        "--ray", default=None, metavar="ADDRESS", help="run the chunks on a Ray cluster (e.g. auto or ray://host:10001)"
    )
    parser.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes")
    parser.add_argument("--batch-size", type=positive_int, default=32, help="scenes per policy call")
    parser.add_argument("--overwrite", action="store_true", help="start over where --out holds another run's results")
    parser.add_argument("--json", action="store_true", help="print one JSON object of the means instead of the tables")
    parser.add_argument(
        "--two-stage",
        action="store_true",
        help="also NAVSIM v2's two-stage EPDMS (stage one, stage two, combined; per tag) over the source's mapping",
    )
    add_traffic_agents_argument(parser, "NAVSIM's default: reactive with --two-stage, else non_reactive")
    parser.add_argument(
        "--mapping",
        default=None,
        metavar="FILE",
        help="the two-stage mapping: navsim's train_test_split/*_two_stage.yaml or a JSON list (synthetic-hard has "
        "its own)",
    )


def _run(args) -> int:
    def run(out):
        return evaluate(
            args.policy,
            args.scenes,
            out,
            args.workers,
            args.ray,
            args.limit,
            progress=not args.json,
            batch_size=args.batch_size,
            policy_kwargs=args.policy_kwargs,
            overwrite=args.overwrite,
            two_stage=args.two_stage,
            traffic_agents=args.traffic_agents,
        )

    mapping = _mapping(args) if args.two_stage else None
    if args.out is None:
        with tempfile.TemporaryDirectory() as folder:
            table = run(Path(folder) / "rows.parquet")
    else:
        table = run(args.out)
    result = summary(table)
    staged = None
    if mapping is not None:
        staged = two_stage_summary(table, mapping)
        if args.out:
            write_json(f"{Path(args.out).with_suffix('')}.two_stage.json", staged)
    if args.json:
        means = {name: result["all"][f"{name}_v1"] for name in NAVSIM_V1_TABLE}
        means.update({name: result["all"][f"{name}_v2"] for name in V2_ONLY})
        source = source_kind(args.scenes) if isinstance(args.scenes, str) else "custom"
        print(
            json.dumps(
                strict_json(
                    {
                        "source": source,
                        "policy": policy_label(args.policy),
                        "scenes": result["all"]["scenes"],
                        "invalid": result["invalid"],
                        **means,
                        **(
                            {}
                            if staged is None
                            else {"two_stage": {k: v for k, v in staged["all"].items() if k != "columns"}}
                        ),
                    }
                ),
                allow_nan=False,
            )
        )
    else:
        print(f"{policy_label(args.policy)} on {result['all']['scenes']} scenes of {args.scenes} (%)")
        print(markdown_summary(result, "v1"))
        print()
        print(markdown_summary(result, "v2"))
        where = f"; tables in {Path(args.out).with_suffix('')}.md, .csv and .json" if args.out else ""
        print(f"{table.num_rows} scenes, {result['invalid']} invalid{where}")
        if staged is not None:
            reacting = (args.traffic_agents or "reactive") == "reactive"
            print(f"\ntwo-stage EPDMS (%), traffic {'reacting to the plan' if reacting else 'replaying its log'}")
            print(markdown_two_stage(staged))
    failed = failures(table)
    for line in failed:
        print(f"invalid: {line}", file=sys.stderr)
    return 1 if failed else 0


def _headline(row: dict) -> dict:
    return {key: row[key] for key in ("groups", "stage_one", "stage_two", "combined")}


def _mapping(args) -> list:
    """--mapping, or the source's own (`synthetic-hard`)."""
    if args.mapping is not None:
        return read_mapping(args.mapping)
    source = open_source(args.scenes, args.limit)
    if not hasattr(source, "two_stage_mapping"):
        raise SpecError(f"--two-stage: {args.scenes!r} carries no two-stage mapping; give navsim's with --mapping")
    return source.two_stage_mapping()


COMMAND = Command(
    "any policy on any scenes: NAVSIM's v1 / v2 tables (--out keeps the rows as resumable parquet)",
    _arguments,
    _run,
    aliases=("evaluate",),
)
