"""Which reader a scene spec goes to, and the source it opens: a split name, `highway-N`, a path of
any format navplan reads, a user's `package.module:Name`, or several of them joined by `+`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from navplan.core.object_spec import SpecError, import_object, is_object_spec, user_call
from navplan.data.scene import Scene
from navplan.data.scene_source import (
    ConcatSource,
    GuardedSource,
    JsonSceneFiles,
    SceneList,
    SceneSource,
    SceneSourceNotFound,
    SyntheticScenes,
    limited,
)
from navplan.data.synthetic import SPLITS, check_split_version

KNOWN_FORMATS = (
    "scene JSON files (navsim_ref_scene/1 or /2), Argoverse 2 sensor logs or scenarios, NAVSIM / OpenScene log "
    "pickles, NAVSIM metric caches (metric_cache.pkl, metadata/*.csv) and .npz scene stores"
)
"""What `open_source` reads, named where a folder holds none of it."""


SOURCE_KINDS = ("synthetic", "synthetic_hard", "highway", "object", "store", "av2", "metric_cache", "navsim", "json")


def source_kind(spec: str | Path) -> str:
    """Which reader a scene spec goes to (one of `SOURCE_KINDS`); a usage error for one that names
    nothing readable."""
    text = str(spec)
    if not text.strip():
        raise SpecError(
            "scenes is empty: give a split name (e.g. synthetic-test), highway-N, a path or package.module:Name"
        )
    if text == "synthetic-hard":
        return "synthetic_hard"
    if text in SPLITS:
        return "synthetic"
    if text.startswith("highway-") and text[len("highway-") :].isdigit():
        return "highway"
    path = Path(text)
    if is_object_spec(text) and not path.exists():
        return "object"
    if not path.exists():
        raise SceneSourceNotFound(
            f"scene source {text!r}: no such file or folder (known names: {sorted(SPLITS)}, synthetic-hard, highway-N, "
            "or package.module:Name)"
        )
    if path.suffix == ".npz":
        return "store"
    from navplan.data.metric_cache_files import is_metric_cache_spec

    if is_metric_cache_spec(path):  # first: its index or its layout tells at once, no walk of the tree
        return "metric_cache"
    if path.is_dir() and (
        next(path.rglob("city_SE3_egovehicle.feather"), None) or next(path.rglob("scenario_*.parquet"), None)
    ):
        return "av2"
    if path.suffix == ".pkl" or (path.is_dir() and next(path.rglob("*.pkl"), None)):
        return "navsim"
    if path.is_dir() or path.suffix == ".json":
        return "json"
    raise SpecError(
        f"unknown scene source {text!r}: expected one of {sorted(SPLITS)}, highway-N, a .json file or folder, a "
        f".npz store, "
        "a folder of AV2 logs, NAVSIM logs or NAVSIM metric caches, or package.module:Name"
    )


def open_source(spec: str | Path | SceneSource, limit: int | None = None) -> SceneSource:
    """A split name (`synthetic-train`, ...; `synthetic-hard`, the two-stage split), `highway-N` (N
    highway-env scenes, cached), a folder
    of Argoverse 2 logs, OpenScene log pickles (maps from `NUPLAN_MAPS_ROOT`), NAVSIM metric caches
    (a cache folder, its `metadata/*.csv` index, one `metric_cache.pkl`, or a list of them), a
    `navsim_ref_scene/1` JSON file or folder, a scene store (`.npz`), a `package.module:Name` of the
    user's own (a `SceneSource`, a sequence of `Scene`s, or a class or zero-argument factory of one),
    or a source object."""
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ValueError(f"scene limit must be a positive integer or None, got {limit!r}")
    if isinstance(spec, SceneSource) and not isinstance(spec, (str, Path)):
        if not type(spec).__module__.startswith("navplan."):  # a user's own object: guarded and validated
            spec = GuardedSource(spec, f"{type(spec).__module__}:{type(spec).__qualname__}")
        return limited(spec, limit)
    if isinstance(spec, (list, tuple)) and spec and all(isinstance(s, (str, Path)) for s in spec):
        return limited(_several(spec), limit)
    if not isinstance(spec, (str, Path)):
        raise SpecError(
            f"scenes must be a source name, a path, a list of paths or a SceneSource, got {type(spec).__name__}"
        )
    text, path = str(spec), Path(spec)
    if "+" in text and not path.exists():  # several sources read as one, in order
        return limited(ConcatSource([open_source(part) for part in text.split("+")], text), limit)
    kind = source_kind(text)
    if kind == "synthetic":
        return SyntheticScenes(text, limit)
    if kind == "synthetic_hard":  # a limit keeps whole groups: the two-stage mapping needs all their frames
        from navplan.data.synthetic_hard import FRAMES_PER_GROUP, SyntheticHardScenes

        return SyntheticHardScenes(None if limit is None else -(-limit // FRAMES_PER_GROUP))
    if kind == "highway":
        from navplan.sources.highway import HighwayScenes

        return HighwayScenes(int(text[len("highway-") :]), limit=limit)
    if kind == "object":
        return limited(_user_source(text), limit)
    if kind == "store":
        from navplan.sources.store import load_store_entries, store_digest, store_metadata

        check_split_version(store_metadata(path), str(path))
        scenes, caches = load_store_entries(path)
        return limited(SceneList(scenes, path.stem, caches, store_digest(path)), limit)
    if kind == "av2":
        from navplan.data.av2_logs import load_av2_logs

        return limited(SceneList(load_av2_logs(path), path.name), limit)
    if kind == "metric_cache":
        from navplan.data.metric_cache_files import open_metric_caches

        return limited(open_metric_caches([path], path.name), limit)
    if kind == "navsim":
        from navplan.data.navsim import load_navsim_scenes

        return limited(SceneList(load_navsim_scenes(path), path.name), limit)
    if path.is_dir():
        files = sorted(f for f in path.glob("*.json") if not f.name.endswith(".official.json"))
        if not files:
            raise SceneSourceNotFound(f"{path}: none of the formats navplan reads is in it ({KNOWN_FORMATS})")
        return limited(JsonSceneFiles(files, path.name), limit)
    from navplan.data.json_scene import load_json_scene

    return limited(SceneList([load_json_scene(path).scene], path.stem), limit)


def _several(specs: Sequence[str | Path]) -> SceneSource:
    """A list of specs as one source: metric caches as one cache source, anything else in order."""
    from navplan.data.metric_cache_files import open_metric_caches

    name = "+".join(_short_name(Path(s)) for s in specs)
    if all(source_kind(s) == "metric_cache" for s in specs):
        return open_metric_caches(specs, name)
    return ConcatSource([open_source(s) for s in specs], name)


def _short_name(path: Path) -> str:
    """A spec's name in a list: a cache file by its token (its folder), anything else by its own name."""
    return path.parent.name if path.name == "metric_cache.pkl" else path.name


def _user_source(spec: str) -> SceneSource:
    """The user's own source named by `package.module:Name`: a source, a sequence of scenes, or a
    class / zero-argument factory returning one."""
    value: Any = import_object(spec)
    if isinstance(value, type) or (callable(value) and not isinstance(value, SceneSource)):
        value = user_call(f"scenes {spec!r}: building the source", value)
    if isinstance(value, SceneSource):
        return GuardedSource(value, spec)
    if isinstance(value, (list, tuple)) and all(isinstance(s, Scene) for s in value):
        return SceneList(value, spec)
    raise SpecError(
        f"scenes {spec!r}: expected a SceneSource (len, token, scene, index_of), a sequence of Scene, or a "
        f"class or factory of one; got {type(value).__name__}"
    )
