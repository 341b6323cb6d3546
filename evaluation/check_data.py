"""`navplan check-data PATH`: what a data folder holds before anything trains on it: its logs,
frames and maps, found and missing, how many scenes would load, and the first failure by name.

Reads NAVSIM / OpenScene log pickles (maps under `--maps` or `NUPLAN_MAPS_ROOT`), NAVSIM metric
caches, Argoverse 2 sensor logs and motion-forecasting scenarios, `navsim_ref_scene/1` JSON files
and scene stores; a folder of none of these is reported with the formats it looked for.
Every scene is built as `open_source` builds it, so the count is what the env would see.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

from navplan.core.atomic import strict_json
from navplan.core.object_spec import SpecError
from navplan.evaluation.cli.commands import Command
from navplan.sources.catalog import KNOWN_FORMATS, source_kind


def check_data(path: str | Path, map_root: str | None = None) -> dict:
    """A report: {path, kind, items: [{name, kind, frames, windows, scenes, error, ...}], maps,
    scenes, failed, first_failure}."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    try:
        kind = source_kind(path)  # the reader `open_source` would use
    except SpecError as error:
        return _report(path, "unknown", [{"name": str(path), "kind": "unknown", "scenes": 0, "error": str(error)}], {})
    if kind == "store":
        return _report(path, kind, [_store(path)], {})
    if kind == "av2":
        return _report(path, kind, _av2(path), {})
    if kind == "metric_cache":
        return _report(path, kind, _metric_caches(path), {})
    if kind == "navsim":
        return _report(path, kind, *_navsim(path, map_root))
    items = _json_scenes(path)
    if not items:  # a folder of none of the formats: say which ones were looked for
        return _report(path, "unknown", [{"name": str(path), "kind": "unknown", "scenes": 0, "error": KNOWN}], {})
    return _report(path, kind, items, {})


KNOWN = f"no data navplan reads: it looks for {KNOWN_FORMATS}"


def _report(path: Path, kind: str, items: list[dict], maps: dict) -> dict:
    if not items:  # nothing of the kind found: say what was looked for, not "0 of 0 failed"
        items = [{"name": str(path), "kind": kind, "scenes": 0, "error": f"no {kind} scene files found in it"}]
    failures = [f"{item['name']}: {item['error']}" for item in items if item.get("error")]
    return {
        "path": str(path),
        "kind": kind,
        "items": items,
        "maps": maps,
        "scenes": sum(item.get("scenes", 0) for item in items),
        "failed": len(failures),
        "first_failure": failures[0] if failures else None,
    }


def _attempt(item: dict, build: Callable[[], int]) -> dict:
    """Run `build` (returns the scenes it made); a failure is recorded by its message."""
    try:
        item["scenes"] = build()
        item["error"] = None
    except Exception as error:  # a diagnosis: whatever a reader raises on this item is what the user needs to see
        item.setdefault("scenes", 0)
        item["error"] = f"{type(error).__name__}: {error}"
    return item


def _store(path: Path) -> dict:
    from navplan.sources.store import load_store_entries

    return _attempt({"name": path.name, "kind": "store"}, lambda: len(load_store_entries(path)[0]))


def _json_scenes(path: Path) -> list[dict]:
    from navplan.data.json_scene import load_json_scene

    def build(file: Path) -> int:
        load_json_scene(file)
        return 1

    files = (
        [path] if path.is_file() else sorted(f for f in path.glob("*.json") if not f.name.endswith(".official.json"))
    )
    return [_attempt({"name": f.name, "kind": "json"}, lambda f=f: build(f)) for f in files]


def _metric_caches(path: Path) -> list[dict]:
    """One item per NAVSIM metric cache: its token, the NAVSIM version that wrote it, its frame type."""
    from navplan.data.metric_cache import read_metric_cache
    from navplan.data.metric_cache_files import find_metric_caches

    try:
        files = find_metric_caches(path)
    except ValueError as error:
        return [{"name": str(path), "kind": "metric_cache", "scenes": 0, "error": str(error)}]
    items = []
    for file in files:
        item = {"name": file.parent.name, "kind": "metric_cache"}

        def build(file=file, item=item) -> int:
            scene = read_metric_cache(file)
            item.update(version=scene.scoring_inputs.version, frame=scene.frame_type, agents=scene.num_agents)
            return 1

        items.append(_attempt(item, build))
    return items


def _av2(root: Path) -> list[dict]:
    from navplan.data.av2 import SensorLog, _annotations_path, _map_path
    from navplan.data.av2_scenario import load_scenario

    items = []
    for log_dir in sorted({p.parent for p in root.rglob("city_SE3_egovehicle.feather")}):
        item = {"name": log_dir.name, "kind": "sensor_log"}
        for key, find in (("annotations", _annotations_path), ("map", _map_path)):
            try:
                item[key] = find(log_dir).name
            except ValueError:
                item[key] = None

        def build(log_dir=log_dir, item=item) -> int:
            log = SensorLog(log_dir)
            centres = log.window_centres()
            item.update(frames=len(log.frames), windows=len(centres))
            for j in centres:
                log.scene(j)
            return len(centres)

        items.append(_attempt(item, build))
    for path in sorted(root.rglob("scenario_*.parquet")):
        item = {
            "name": path.parent.name,
            "kind": "scenario",
            "map": next((m.name for m in sorted(path.parent.glob("log_map_archive_*.json"))), None),
        }

        def scenario(path=path, item=item) -> int:
            item["windows"] = len(load_scenario(path))
            return item["windows"]

        items.append(_attempt(item, scenario))
    return items


def _navsim(root: Path, map_root: str | None) -> tuple[list[dict], dict]:
    from navplan.data.navsim import NavsimLog, SceneFilter, _window_starts, log_paths, read_log
    from navplan.data.nuplan_map import MAP_VERSION, NuPlanMapError, gpkg_path

    map_root = map_root or os.environ.get("NUPLAN_MAPS_ROOT")
    version = os.environ.get("NUPLAN_MAP_VERSION", MAP_VERSION)
    found, missing = set(), {}
    items = []
    try:
        paths = log_paths(root)  # the logs `open_source` reads, no more
    except ValueError as error:
        return [{"name": str(root), "kind": "navsim_log", "scenes": 0, "error": str(error)}], {}
    for path in paths:
        item = {"name": path.name, "kind": "navsim_log"}

        def build(path=path, item=item) -> int:
            frames = read_log(path)
            locations = sorted({str(f.get("map_location", "")) for f in frames})
            starts, history = _window_starts(len(frames), SceneFilter()), SceneFilter().num_history_frames
            # NAVSIM's filter drops them
            no_route = sum(not frames[start + history - 1].get("roadblock_ids") for start in starts)
            item.update(frames=len(frames), windows=len(starts), windows_without_route=no_route, maps=locations)
            for location in locations:
                if map_root is None:
                    missing[location] = "no map root: pass --maps or set NUPLAN_MAPS_ROOT"
                    continue
                try:
                    gpkg_path(Path(map_root), location, version)
                    found.add(location)
                except NuPlanMapError as error:
                    missing[location] = str(error)
            if map_root is None:
                raise ValueError("no nuPlan map root: pass --maps or set NUPLAN_MAPS_ROOT")
            return len(NavsimLog(path, map_root, version).scenes())

        items.append(_attempt(item, build))
    return items, {"root": map_root, "version": version, "found": sorted(found), "missing": missing}


def format_report(report: dict) -> str:
    lines = [f"{report['path']}: {report['kind']}"]
    for item in report["items"]:
        details = ", ".join(
            f"{k.replace('_', ' ')} {v}"
            for k, v in item.items()
            if k not in ("name", "kind", "scenes", "error") and v not in (None, [])
        )
        status = f"-> {item.get('scenes', 0)} scenes" if not item.get("error") else f"FAILED: {item['error']}"
        lines.append(f"  {item['kind']} {item['name']}" + (f" ({details})" if details else "") + f" {status}")
    if report["maps"]:
        maps = report["maps"]
        lines.append(
            f"  maps ({maps['root']}, {maps['version']}): found {maps['found'] or 'none'}"
            + "".join(f"\n    missing {name}: {why}" for name, why in maps["missing"].items())
        )
    lines.append(
        f"{report['scenes']} scenes would load; {report['failed']} of {len(report['items'])} items failed"
        + (f"; first failure: {report['first_failure']}" if report["first_failure"] else "")
    )
    return "\n".join(lines)


def run_check_data(path: str, map_root: str | None = None, as_json: bool = False) -> int:
    report = check_data(path, map_root)
    print(json.dumps(strict_json(report)) if as_json else format_report(report))
    return 0 if report["failed"] == 0 and report["scenes"] > 0 else 1


def _arguments(parser) -> None:
    parser.add_argument(
        "--scenes",
        required=True,
        metavar="PATH",
        help="a NAVSIM / OpenScene log folder, a NAVSIM metric cache, an AV2 folder, scene JSON files or a .npz store",
    )
    parser.add_argument("--maps", default=None, help="nuPlan map root (default: $NUPLAN_MAPS_ROOT)")
    parser.add_argument("--json", action="store_true", help="the report as one JSON object")


COMMAND = Command(
    "what a data folder holds: logs, frames, maps found and missing, scenes that would load",
    _arguments,
    lambda args: run_check_data(args.scenes, args.maps, args.json),
)
