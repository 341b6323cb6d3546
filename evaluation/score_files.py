"""`navplan score FILE.json ...`: score every candidate of plain-JSON scenes, officially laid out."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from navplan.envs.atomic import strict_json
from navplan.envs.data.json_scene import JsonScene, load_json_scene
from navplan.envs.scene import SceneError
from navplan.envs.scoring.cache import ScoringCache
from navplan.envs.scoring.metric_table import metric_names
from navplan.envs.scoring.scorer import V1_NAMES, score
from navplan.evaluation.commands import Command


def score_json_scene(item: JsonScene, versions: Iterable[str]) -> dict:
    """One object per file, laid out like the `*.official.json` files."""
    cache = ScoringCache(item.scene)
    plans = np.stack([c.poses for c in item.candidates])
    out: dict = {"scene": item.scene.token}
    for version in versions:
        previous = None
        if (
            version == "v2"
            and item.scene.previous_ego is not None
            and all(c.previous_poses is not None for c in item.candidates)
        ):
            previous = np.stack([c.previous_poses for c in item.candidates])
        result = score(cache, plans, version, previous_plans=previous)
        rows = []
        for i, candidate in enumerate(item.candidates):
            row = {"name": candidate.name}
            if version == "v1":
                row.update({n: float(getattr(result, n)[i]) for n in V1_NAMES})
            else:
                for n in metric_names("v2"):
                    value = float(getattr(result, n)[i])
                    row[n] = None if math.isnan(value) else value
                row["EPDMS_one_stage"] = float(result.EPDMS[i])
            rows.append(row)
        out[version] = {
            "navsim": version,
            "scene": item.scene.token,
            "route_lane_ids": list(cache.route_lane_ids),
            "candidates": rows,
        }
    return out


def run(paths: list[str], version: str, as_json: bool) -> int:
    versions = ("v1", "v2") if version == "both" else (version,)
    failed = 0
    for path in paths:
        try:
            item = load_json_scene(path)
            if not item.candidates:
                raise SceneError(f"{path}: key 'candidates': no candidate plans to score")
            result = score_json_scene(item, versions)
        except (SceneError, ValueError) as error:
            failed += 1
            print(f"error: {error}", file=sys.stderr)
            continue
        # an unreadable path or geometry the checks let through: this file fails, the rest are scored
        except Exception as error:
            failed += 1
            print(f"error: {path}: {type(error).__name__}: {error}", file=sys.stderr)
            continue
        if as_json:
            print(json.dumps(strict_json(result), allow_nan=False))
        else:
            _print_table(Path(path).name, result, versions)
    return 1 if failed else 0


def _print_table(name: str, result: dict, versions) -> None:
    for version in versions:
        rows = result[version]["candidates"]
        columns = [k for k in rows[0] if k != "name"]
        print(f"{name} [{version}]")
        print("  " + f"{'candidate':<28}" + "".join(f"{c:>8}" for c in columns))
        for row in rows:
            cells = "".join(f"{'-' if row[c] is None else format(row[c], '.3f'):>8}" for c in columns)
            print("  " + f"{row['name'][:28]:<28}" + cells)


def _arguments(parser) -> None:
    parser.add_argument("files", nargs="+", help="scene files (navsim_ref_scene/1)")
    parser.add_argument("--version", choices=("v1", "v2", "both"), default="both", help="PDMS (v1), EPDMS (v2) or both")
    parser.add_argument("--json", action="store_true", help="one JSON object per file, laid out like *.official.json")


COMMAND = Command(
    "score the candidates of navsim_ref_scene/1 JSON files",
    _arguments,
    lambda args: run(args.files, args.version, args.json),
)
