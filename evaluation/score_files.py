"""`navplan score FILE ...`: score every candidate of plain-JSON scenes, or given plans on NAVSIM metric
caches, laid out as NAVSIM's official result files (`*.official.json`, `scores/*.scores.json`).

Metric caches take their plans from `--plans PLANS.json`: `{token: [{"name", "poses" [8 x 3], and
optionally "previous_poses" [8 x 3] for v2's EC}, ...]}`. A cache scores the NAVSIM version that
wrote it; `--version both` scores each cache's own, a version it cannot score fails that file.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from navplan.core.atomic import strict_json
from navplan.core.object_spec import SpecError
from navplan.data.constants import PLAN_POSES
from navplan.data.json_scene import Candidate, JsonScene, load_json_scene
from navplan.data.metric_cache import read_metric_cache
from navplan.data.metric_cache_files import find_metric_caches, is_metric_cache_spec
from navplan.data.scene import Scene, SceneError
from navplan.evaluation.cli.commands import Command, add_traffic_agents_argument
from navplan.scoring.cache import ScoringCache
from navplan.scoring.metric_table import metric_names
from navplan.scoring.scorer import V1_NAMES, check_plans, score
from navplan.scoring.traffic.parameters import NON_REACTIVE, check_traffic_agents


def score_json_scene(item: JsonScene, versions: Iterable[str], traffic_agents: str = NON_REACTIVE) -> dict:
    """One object per file, laid out like the `*.official.json` files."""
    return score_candidates(item.scene, item.candidates, versions, traffic_agents)


def score_candidates(
    scene: Scene, candidates: list[Candidate], versions: Iterable[str], traffic_agents: str = NON_REACTIVE
) -> dict:
    """Named candidate plans on one scene, laid out like the `*.official.json` files; v2 among the
    traffic `traffic_agents` names (v1 always replays the logs, as NAVSIM v1.1)."""
    cache = ScoringCache(scene)
    plans = np.stack([c.poses for c in candidates])
    out: dict = {"scene": scene.token}
    for version in versions:
        previous = None
        if (
            version == "v2"
            and cache.previous_state is not None
            and all(c.previous_poses is not None for c in candidates)
        ):
            previous = np.stack([c.previous_poses for c in candidates])
        traffic = traffic_agents if version == "v2" else NON_REACTIVE
        result = score(cache, plans, version, previous_plans=previous, traffic_agents=traffic)
        rows = []
        for i, candidate in enumerate(candidates):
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
            "scene": scene.token,
            "route_lane_ids": list(cache.route_lane_ids),
            **({"traffic_agents": traffic} if traffic != NON_REACTIVE else {}),
            "candidates": rows,
        }
    return out


def run(
    paths: list[str],
    version: str,
    as_json: bool,
    plans_path: str | None = None,
    traffic_agents: str | None = None,
) -> int:
    versions = ("v1", "v2") if version == "both" else (version,)
    traffic = check_traffic_agents(traffic_agents or NON_REACTIVE, version if version != "both" else None)
    failed = 0
    jobs = _jobs(paths)
    if any(kind == "metric_cache" for kind, _ in jobs) and plans_path is None:
        raise SpecError("metric caches hold no plans: give them with --plans PLANS.json ({token: [{name, poses}]})")
    plans = None if plans_path is None else read_plans(plans_path)
    for kind, path in jobs:
        try:
            if kind == "failed":
                raise SceneError(path)
            if kind == "metric_cache":
                scene = read_metric_cache(path)
                wanted = tuple(v for v in versions if version != "both" or v == scene.scoring_inputs.version)
                result = score_candidates(scene, _plans_for(plans, scene.token, plans_path), wanted, traffic)
            else:
                item = load_json_scene(path)
                if not item.candidates:
                    raise SceneError(f"{path}: key 'candidates': no candidate plans to score")
                result = score_json_scene(item, versions, traffic)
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
            name = result["scene"] if kind == "metric_cache" else Path(path).name
            _print_table(name, result, [v for v in versions if v in result])
    return 1 if failed else 0


def _jobs(paths: list[str]) -> list[tuple[str, Path]]:
    """(kind, file) for every path: a metric cache file, folder or index expands to its cache files;
    one whose index cannot be read fails on its own (`("failed", message)`), the others are scored."""
    jobs = []
    for text in paths:
        path = Path(text)
        if path.exists() and is_metric_cache_spec(path):  # a missing file fails as its own row below
            try:
                jobs += [("metric_cache", f) for f in find_metric_caches(path)]
            except SceneError as error:
                jobs.append(("failed", str(error)))
        else:
            jobs.append(("json", path))
    return jobs


def read_plans(path: str | Path) -> dict[str, list[Candidate]]:
    """`{token: [{"name", "poses", "previous_poses"?}, ...]}` as candidates, every entry checked by name."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such plans file") from None
    except (UnicodeDecodeError, ValueError) as error:
        raise ValueError(f"{path}: not a JSON file ({error})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected an object mapping each cache's token to its plans")
    out = {}
    for token, entries in data.items():
        if not isinstance(entries, list) or not entries:
            raise ValueError(f"{path}: key {token!r}: expected a non-empty list of {{name, poses}}")
        candidates = []
        for i, entry in enumerate(entries):
            where = f"{path}: {token}[{i}]"
            if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or "poses" not in entry:
                raise ValueError(f"{where}: expected {{'name': str, 'poses': [[x, y, heading] x 8]}}")
            unknown = sorted(set(entry) - {"name", "poses", "previous_poses"})
            if unknown:
                raise ValueError(f"{where}: unknown key(s) {unknown}")
            previous = entry.get("previous_poses")
            candidates.append(
                Candidate(
                    entry["name"],
                    _plan(entry["poses"], f"{where} ({entry['name']!r}).poses"),
                    None if previous is None else _plan(previous, f"{where} ({entry['name']!r}).previous_poses"),
                )
            )
        out[token] = candidates
    return out


def _plan(value, where: str) -> np.ndarray:
    """One NAVSIM `Trajectory.poses`: 8 finite [x, y, heading], 0.5 s apart, ego frame (`check_plans`
    checks the poses; a list of several plans is not one)."""
    poses = check_plans(value, where)
    if len(poses) != 1:
        raise ValueError(f"{where}: expected one plan of {PLAN_POSES} poses [x, y, heading], got {len(poses)} plans")
    return poses[0]


def _plans_for(plans: dict, token: str, path) -> list[Candidate]:
    if token not in plans:
        raise ValueError(f"{path}: holds no plans for metric cache {token!r}")
    return plans[token]


def _print_table(name: str, result: dict, versions) -> None:
    for version in versions:
        rows = result[version]["candidates"]
        columns = [k for k in rows[0] if k != "name"]
        print(f"{name} [{version}]")
        widths = [max(8, len(c) + 2) for c in columns]  # a long name (EPDMS_one_stage) keeps its gap
        print("  " + f"{'candidate':<28}" + "".join(f"{c:>{w}}" for c, w in zip(columns, widths, strict=True)))
        for row in rows:
            cells = "".join(
                f"{'-' if row[c] is None else format(row[c], '.3f'):>{w}}" for c, w in zip(columns, widths, strict=True)
            )
            print("  " + f"{row['name'][:28]:<28}" + cells)


def _arguments(parser) -> None:
    parser.add_argument(
        "files", nargs="+", help="scene files (navsim_ref_scene/1), or NAVSIM metric caches (files, folders, index)"
    )
    parser.add_argument("--plans", default=None, metavar="PLANS.json", help="the plans to score on metric caches")
    parser.add_argument("--version", choices=("v1", "v2", "both"), default="both", help="PDMS (v1), EPDMS (v2) or both")
    parser.add_argument("--json", action="store_true", help="one JSON object per file, laid out like *.official.json")
    add_traffic_agents_argument(parser)


COMMAND = Command(
    "score the candidates of navsim_ref_scene/1 JSON files, or given plans on NAVSIM metric caches",
    _arguments,
    lambda args: run(args.files, args.version, args.json, args.plans, args.traffic_agents),
)
