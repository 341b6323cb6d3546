"""The logged human beside the rule-based references and a frame-only expert, per scenario tag.

The human of split version 2 acts only on what it could see; a benchmark a planner can win from
its observation needs that human to drive well wherever the hazard shows itself in the frame, and
only there. Scores the human, constant velocity and PDM-Closed (v1 PDMS) on each scene of the given
splits, beside two calibrations: the human's own model driven from the t = 0 observation alone
(`frame_only_human`: the agents seen now, forecast from their history; what separates it from the
human is what no planner can win from the frame) and PDM-Closed planning against constant-acceleration
forecasts from the agents' history (`pdm_closed_const_accel`: what its constant-velocity forecast costs
it). Reports, per split and tag, the mean PDMS of each, the scene count and the human's DAC, with the
`unforeseeable` scenes kept apart (`foreseeable` rows leave them out).

    python -m experiments.human_per_tag --splits synthetic-val synthetic-test --out docs/results/human_per_tag.json
"""

from __future__ import annotations

import sys
from collections import defaultdict

import numpy as np
from tqdm import tqdm

from navplan.core.atomic import write_json
from navplan.data.geometry import absolute_to_relative
from navplan.data.synthetic import SPLIT_VERSION, frame_only_human_poses, generate_scene, reaction_time_s, split_size
from navplan.evaluation.cli.commands import Command, positive_int, print_json, run_command
from navplan.scoring.cache import ScoringCache
from navplan.scoring.planning.baselines import constant_velocity_plan, human_plan, pdm_closed_plan
from navplan.scoring.scorer import score

PLANNERS = ("human", "constant_velocity", "pdm_closed", "frame_only_human", "pdm_closed_const_accel")


def split_rows(split: str, limit: int | None = None) -> list[dict]:
    """One row per scene: its tags, reaction time and each planner's PDMS (and the human's DAC)."""
    rows = []
    count = split_size(split) if limit is None else min(limit, split_size(split))
    for index in tqdm(range(count), desc=split, unit="scene", leave=False):
        scene = generate_scene(split, index)
        cache = ScoringCache(scene)
        frame_only = frame_only_human_poses(split, index)
        plans = np.stack(
            [
                human_plan(scene),
                constant_velocity_plan(scene),
                pdm_closed_plan(cache),
                absolute_to_relative(frame_only[0], frame_only[5:41:5]),
                pdm_closed_plan(cache, forecast="constant_acceleration"),
            ]
        )
        result = score(cache, plans, "v1")
        rows.append(
            {
                "token": scene.token,
                "tags": list(scene.tags),
                "reaction_s": reaction_time_s(split, index),
                "human_dac": float(result.DAC[0]),
                **{name: float(result.PDMS[i]) for i, name in enumerate(PLANNERS)},
            }
        )
    return rows


def per_tag(rows: list[dict]) -> dict:
    """{tag: {"scenes", "foreseeable_scenes", <planner>, "foreseeable_<planner>", "human_dac_min"}}."""
    groups = defaultdict(list)
    for row in rows:
        for tag in ["all", *row["tags"]]:
            groups[tag].append(row)
    table = {}
    for tag, group in sorted(groups.items()):
        foreseeable = [r for r in group if "unforeseeable" not in r["tags"]]
        entry = {"scenes": len(group), "foreseeable_scenes": len(foreseeable)}
        for name in PLANNERS:
            entry[name] = float(np.mean([r[name] for r in group]))
            if foreseeable:
                entry[f"foreseeable_{name}"] = float(np.mean([r[name] for r in foreseeable]))
        entry["human_dac_min"] = float(min(r["human_dac"] for r in group))
        table[tag] = entry
    return table


def run_study(splits: list[str], limit: int | None, out: str) -> dict:
    result = {"split_version": SPLIT_VERSION, "limit": limit, "splits": {}}
    for split in splits:
        rows = split_rows(split, limit)
        result["splits"][split] = {"tags": per_tag(rows), "scenes": rows}
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument("--splits", nargs="+", default=["synthetic-val", "synthetic-test"])
    parser.add_argument("--limit", type=positive_int, default=None, help="the first N scenes of each split")
    parser.add_argument("--out", default="results/human_per_tag.json")


def _run(args) -> int:
    result = run_study(args.splits, args.limit, args.out)
    print_json({split: part["tags"]["all"] for split, part in result["splits"].items()})
    return 0


COMMAND = Command(
    "The human, constant velocity, PDM-Closed and the frame-only calibrations per scenario tag", _arguments, _run
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.human_per_tag")


if __name__ == "__main__":
    sys.exit(main())
