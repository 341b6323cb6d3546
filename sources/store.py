"""The scene store: many scenes in one compressed `.npz` file, versioned and checksummed, no pickles.

Layout: every array field of every scene is flattened and concatenated per field (one archive
member per field, not per scene, so 10,000 scenes load in one pass); names, ids and shapes go in a
JSON manifest member; the manifest carries a SHA-256 per member and a `manifest_sha256` member holds
the manifest's own, both checked on load, so a truncated or edited file (an array, a token, a speed
limit) is reported instead of silently giving other scenes or a stale stored PDM-Closed.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from navplan.core.atomic import atomic_path
from navplan.data.scene import Area, Lane, MapData, Rings, Roadblock, Scene, SceneError, ScoringInputs
from navplan.scoring.scorer import SCORER_VERSION

STORE_FORMAT = "navplan_store/3"  # 2: the manifest is checksummed too; 3: frame type and metric caches' inputs
READABLE_FORMATS = ("navplan_store/2", STORE_FORMAT)  # a format-2 store holds no metric-cache scene
CACHE_FIELDS = ("pdm_closed_v1", "pdm_closed_v2")  # PDM-Closed's poses [51, 3], the costly part of a scoring cache
ARRAY_FIELDS = {
    "ego_times": np.float64,
    "ego_states": np.float64,
    "agent_categories": np.int64,
    "agent_sizes": np.float64,
    "agent_times": np.float64,
    "agent_poses": np.float64,
    "agent_velocities": np.float64,
    "agent_valid": np.bool_,
    "traffic_light_red": np.bool_,
    "agent_occluded": np.bool_,
    "human_future": np.float64,
    "previous_ego": np.float64,
    "agent_history_times": np.float64,  # absent from stores written before agent history
    "agent_history_poses": np.float64,
    "agent_history_velocities": np.float64,
    "agent_history_valid": np.bool_,
}
TEXT_FIELDS = (
    "token",
    "log_name",
    "map_name",
    "source",
    "timestamp_us",
    "previous_token",
    "driving_command",
    "tags",
    "camera_paths",
    "lidar_path",
    "feature_key",
    "agent_ids",
    "route_roadblock_ids",
    "traffic_light_ids",
)
MAP_ARRAYS = ("lane_polygon", "lane_centerline", "block_polygon", "intersection_polygon", "carpark_polygon")
INPUT_ARRAYS = {  # a metric cache's `ScoringInputs`, member `inputs_<name>`
    "initial_state": np.float64,
    "pdm_closed_times_us": np.int64,
    "pdm_closed_poses": np.float64,
    "centerline": np.float64,
    "drivable_layers": np.int64,
    "drivable_vertices": np.float64,
    "drivable_offsets": np.int64,
    "agent_corners": np.float64,
    "agent_centroids": np.float64,
    "history_times_us": np.int64,
    "history_states": np.float64,
    "red_light_vertices": np.float64,
    "red_light_offsets": np.int64,
    "red_light_on": np.bool_,
    "agent_now": np.bool_,
}
INPUT_TEXT = ("version", "route_lane_ids", "drivable_ids", "red_light_ids")


class StoreError(SceneError):
    """A scene store is missing, corrupt, or of another format version; the message names the file."""


ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the zip format's earliest date: no time of writing in a store's bytes


class _Packer:
    """Collects ragged arrays per member and records each piece's shape (None for an absent one)."""

    def __init__(self):
        self.parts: dict[str, list[np.ndarray]] = {}

    def add(self, member: str, array, dtype) -> list | None:
        if array is None:
            return None
        array = np.asarray(array, dtype=dtype)
        self.parts.setdefault(member, []).append(array.ravel())
        return list(array.shape)

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.concatenate(parts) for name, parts in self.parts.items()}


def write_store(
    scenes: Iterable[Scene],
    path: str | os.PathLike,
    metadata: dict | None = None,
    caches: Sequence[dict[str, np.ndarray]] | None = None,
) -> Path:
    """Write scenes atomically; returns the path. `metadata` (JSON-able) is kept in the manifest;
    `caches` (one dict per scene, keys of CACHE_FIELDS) are the scenes' stored scoring caches."""
    path = Path(path)
    packer = _Packer()
    scenes = list(scenes)
    if caches is not None and len(caches) != len(scenes):
        raise ValueError(f"caches: expected one per scene ({len(scenes)}), got {len(caches)}")
    records = []
    for i, scene in enumerate(scenes):
        record = _scene_record(scene, packer)
        if caches is not None:
            record["cache"] = {
                name: packer.add(f"cache_{name}", caches[i][name], np.float64)
                for name in CACHE_FIELDS
                if name in caches[i]
            }
        records.append(record)
    arrays = packer.arrays()
    manifest = {
        "format": STORE_FORMAT,
        "scorer": SCORER_VERSION,
        "scenes": records,
        "metadata": metadata or {},
        "dtypes": {name: str(array.dtype) for name, array in arrays.items()},
        "sha256": {
            name: hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest() for name, array in arrays.items()
        },
    }
    text = json.dumps(manifest).encode()
    members = {
        "manifest": np.frombuffer(text, np.uint8),
        "manifest_sha256": np.frombuffer(hashlib.sha256(text).hexdigest().encode(), np.uint8),
        **arrays,
    }
    with atomic_path(path) as tmp:
        write_npz(tmp, members)
    return path


def write_npz(path: Path, members: dict[str, np.ndarray]) -> None:
    """`np.savez_compressed` with every member dated 1980-01-01: the same scenes give the same bytes
    (numpy stamps the time of writing), so a resumed build ends identical to an uninterrupted one."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for name, array in members.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            with archive.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)


def store_digest(path: str | os.PathLike) -> str:
    """The SHA-256 of the store's manifest, which holds every member's: one digest for its whole content."""
    with _open(Path(path)) as archive:
        _manifest(archive, Path(path))
        return archive["manifest_sha256"].tobytes().decode()


def store_metadata(path: str | os.PathLike) -> dict:
    """The metadata written with the store (cheap: reads the manifest only)."""
    with _open(Path(path)) as archive:
        return _manifest(archive, Path(path))["metadata"]


def load_store(path: str | os.PathLike) -> list[Scene]:
    return load_store_entries(path)[0]


def load_store_entries(path: str | os.PathLike) -> tuple[list[Scene], list[dict[str, np.ndarray]]]:
    """Scenes and their stored scoring caches (empty dicts where none, or for another scorer)."""
    reader = StoreReader(path)
    entries = [reader.entry(i) for i in range(len(reader))]
    return [scene for scene, _ in entries], [cache for _, cache in entries]


class StoreReader:
    """A store opened once: every member read and checked against its checksum up front, each
    scene decoded only when asked for (a large store's first scene costs one scene, not all)."""

    def __init__(self, path: str | os.PathLike):
        self.path = path = Path(path)
        with _open(path) as archive:
            manifest = _manifest(archive, path)
            arrays = {}
            for name, digest in manifest["sha256"].items():
                try:
                    array = archive[name]
                except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as error:
                    raise StoreError(f"{path}: member {name!r} unreadable ({error})") from None
                if hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest() != digest:
                    raise StoreError(f"{path}: member {name!r} fails its checksum (file corrupt or edited)")
                arrays[name] = array
        self.manifest, self._arrays = manifest, arrays
        self._valid_caches = manifest.get("scorer") == SCORER_VERSION
        self._records = manifest["scenes"]
        if not isinstance(self._records, list):
            raise StoreError(f"{path}: the manifest's scenes must be a list of records")
        try:  # where each scene's pieces start in every member
            self._starts, cursor = [], dict.fromkeys(arrays, 0)
            for i, record in enumerate(self._records):
                self._starts.append(dict(cursor))
                for member, size in _record_sizes(record):
                    if member not in arrays and size:
                        raise StoreError(f"{path}: scene record {i} reads member {member!r}, which the store lacks")
                    cursor[member] = cursor.get(member, 0) + size
        except StoreError:
            raise
        except (KeyError, ValueError, TypeError, AttributeError) as error:
            raise StoreError(f"{path}: malformed scene record ({error})") from None
        for member, array in arrays.items():  # the records account for every element, no more, no less
            if array.ndim != 1 or cursor.get(member, 0) != array.size:
                raise StoreError(
                    f"{path}: member {member!r} holds {array.size} values in shape {array.shape}, its scene records "
                    f"{cursor[member]} (a record's shape does not fit what was written)"
                )

    def __len__(self) -> int:
        return len(self._records)

    def entry(self, index: int) -> tuple[Scene, dict[str, np.ndarray]]:
        """Scene `index` and its stored scoring cache (an empty dict where none, or for another scorer)."""
        record, cursors = self._records[index], dict(self._starts[index])

        def take(member: str, shape):
            if shape is None:
                return None
            size = int(np.prod(shape))
            start = cursors[member]
            cursors[member] = start + size
            return self._arrays[member][start : start + size].reshape(shape)

        try:
            scene = _scene_from_record(record, take)
            stored = {name: take(f"cache_{name}", shape) for name, shape in record.get("cache", {}).items()}
            return scene, stored if self._valid_caches else {}
        except SceneError as error:
            raise StoreError(f"{self.path}: {error}") from None
        except (KeyError, ValueError, TypeError) as error:
            raise StoreError(f"{self.path}: malformed scene record ({error})") from None


def _record_sizes(record: dict):
    """(member, element count) of every piece of one scene record, in the order they were packed."""

    def size(shape) -> int:
        if shape is None:
            return 0
        if (
            not isinstance(shape, list)
            or len(shape) > 8
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
        ):
            raise ValueError(f"shape {shape!r} is not a list of non-negative integers")
        return math.prod(shape)

    m = record["map"]
    for lane in m["lanes"]:
        yield "lane_polygon", size(lane["polygon"])
        yield "lane_centerline", size(lane["centerline"])
    for block in m["roadblocks"]:
        yield "block_polygon", size(block["polygon"])
    for area in m["intersections"]:
        yield "intersection_polygon", size(area["polygon"])
    for area in m["carpark_areas"]:
        yield "carpark_polygon", size(area["polygon"])
    for name, shape in record["shapes"].items():
        yield name, size(shape)
    for name, shape in (record.get("inputs") or {}).get("shapes", {}).items():
        yield f"inputs_{name}", size(shape)
    for name, shape in record.get("cache", {}).items():
        yield f"cache_{name}", size(shape)


def _open(path: Path):
    if not path.exists():
        raise StoreError(f"{path}: no such scene store")
    if path.is_dir() or path.stat().st_size == 0:
        raise StoreError(f"{path}: not a readable .npz scene store ({'a folder' if path.is_dir() else 'empty file'})")
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as error:
        raise StoreError(f"{path}: not a readable .npz scene store ({error})") from None


MAX_MANIFEST_BYTES = 1 << 30  # a store of a million scenes has a manifest of a few hundred MB
MAX_MANIFEST_DEPTH = 16  # records nest a map, its lanes and their shapes: a handful of levels


def _manifest(archive, path: Path) -> dict:
    try:
        member = archive.zip.getinfo("manifest.npy")
        if member.file_size > MAX_MANIFEST_BYTES:
            raise StoreError(
                f"{path}: the manifest claims {member.file_size} bytes, more than a store's ({MAX_MANIFEST_BYTES})"
            )
        text = archive["manifest"].tobytes()
        manifest = json.loads(text.decode())
    except (KeyError, ValueError, OSError, EOFError, RecursionError, zipfile.BadZipFile) as error:
        raise StoreError(f"{path}: manifest missing or unreadable ({type(error).__name__}: {error})") from None
    if _bracket_depth(text) > MAX_MANIFEST_DEPTH and _depth(manifest) > MAX_MANIFEST_DEPTH:
        raise StoreError(f"{path}: the manifest nests deeper than a store's ({MAX_MANIFEST_DEPTH} levels)")
    if not isinstance(manifest, dict) or manifest.get("format") not in READABLE_FORMATS:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise StoreError(
            f"{path}: format {found!r}, this version reads {' and '.join(map(repr, READABLE_FORMATS))} "
            "(rebuild it with navplan build-store)"
        )
    try:
        recorded = archive["manifest_sha256"].tobytes().decode()
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as error:
        raise StoreError(f"{path}: manifest checksum missing or unreadable ({error})") from None
    if hashlib.sha256(text).hexdigest() != recorded:
        raise StoreError(f"{path}: the manifest fails its checksum (file corrupt or edited)")
    return manifest


def _bracket_depth(text: bytes) -> int:
    """An upper bound of how deep JSON text nests, in one vectorised pass: brackets inside strings
    count too, so only a text that passes is spared the exact walk (`_depth`)."""
    codes = np.frombuffer(text, np.uint8)
    steps = np.isin(codes, (ord("["), ord("{"))).astype(np.int32) - np.isin(codes, (ord("]"), ord("}")))
    return int(np.cumsum(steps).max(initial=0))


def _depth(value, level: int = 0) -> int:
    """How deep JSON nests (objects and lists), stopping one level past the bound."""
    if level > MAX_MANIFEST_DEPTH or not isinstance(value, (dict, list)):
        return level
    items = value.values() if isinstance(value, dict) else value
    return max((_depth(item, level + 1) for item in items), default=level + 1)


def _scene_record(scene: Scene, packer: _Packer) -> dict:
    record = {name: getattr(scene, name) for name in TEXT_FIELDS}
    for name in ("tags", "camera_paths", "agent_ids", "route_roadblock_ids", "traffic_light_ids"):
        record[name] = list(record[name])
    record["timestamp_us"] = int(scene.timestamp_us)
    record["driving_command"] = int(scene.driving_command)
    record["frame_type"] = scene.frame_type
    record["shapes"] = {name: packer.add(name, getattr(scene, name), dtype) for name, dtype in ARRAY_FIELDS.items()}
    record["inputs"] = None if scene.scoring_inputs is None else _inputs_record(scene.scoring_inputs, packer)
    record["map"] = {
        "lanes": [
            {
                "id": lane.id,
                "roadblock_id": lane.roadblock_id,
                "speed_limit_mps": lane.speed_limit_mps,
                "incoming": list(lane.incoming),
                "outgoing": list(lane.outgoing),
                "connector": lane.connector,
                "polygon": packer.add("lane_polygon", lane.polygon, np.float64),
                "centerline": packer.add("lane_centerline", lane.centerline, np.float64),
            }
            for lane in scene.map.lanes
        ],
        "roadblocks": [
            {
                "id": block.id,
                "lanes": list(block.lanes),
                "incoming": list(block.incoming),
                "outgoing": list(block.outgoing),
                "connector": block.connector,
                "polygon": packer.add("block_polygon", block.polygon, np.float64),
            }
            for block in scene.map.roadblocks
        ],
        "intersections": [
            {"id": a.id, "polygon": packer.add("intersection_polygon", a.polygon, np.float64)}
            for a in scene.map.intersections
        ],
        "carpark_areas": [
            {"id": a.id, "polygon": packer.add("carpark_polygon", a.polygon, np.float64)}
            for a in scene.map.carpark_areas
        ],
    }
    return record


def _input_arrays(inputs: ScoringInputs) -> dict[str, np.ndarray]:
    return {
        "initial_state": inputs.initial_state,
        "pdm_closed_times_us": inputs.pdm_closed_times_us,
        "pdm_closed_poses": inputs.pdm_closed_poses,
        "centerline": inputs.centerline,
        "drivable_layers": inputs.drivable_layers,
        "drivable_vertices": inputs.drivable_polygons.vertices,
        "drivable_offsets": inputs.drivable_polygons.offsets,
        "agent_corners": inputs.agent_corners,
        "agent_centroids": inputs.agent_centroids,
        "history_times_us": inputs.history_times_us,
        "history_states": inputs.history_states,
        "red_light_vertices": inputs.red_light_polygons.vertices,
        "red_light_offsets": inputs.red_light_polygons.offsets,
        "red_light_on": inputs.red_light_on,
        "agent_now": inputs.agent_now,
    }


def _inputs_record(inputs: ScoringInputs, packer: _Packer) -> dict:
    arrays = _input_arrays(inputs)
    record = {name: list(getattr(inputs, name)) for name in INPUT_TEXT if name != "version"}
    record["version"] = inputs.version
    record["shapes"] = {name: packer.add(f"inputs_{name}", arrays[name], dtype) for name, dtype in INPUT_ARRAYS.items()}
    return record


def _inputs_from_record(record: dict, take) -> ScoringInputs:
    a = {name: take(f"inputs_{name}", record["shapes"].get(name)) for name in INPUT_ARRAYS}
    return ScoringInputs(
        version=record["version"],
        initial_state=a["initial_state"],
        pdm_closed_times_us=a["pdm_closed_times_us"],
        pdm_closed_poses=a["pdm_closed_poses"],
        centerline=a["centerline"],
        route_lane_ids=tuple(record["route_lane_ids"]),
        drivable_ids=tuple(record["drivable_ids"]),
        drivable_layers=a["drivable_layers"],
        drivable_polygons=Rings(a["drivable_vertices"], a["drivable_offsets"]),
        agent_corners=a["agent_corners"],
        agent_centroids=a["agent_centroids"],
        history_times_us=a["history_times_us"],
        history_states=a["history_states"],
        red_light_ids=tuple(record["red_light_ids"]),
        red_light_polygons=Rings(a["red_light_vertices"], a["red_light_offsets"]),
        red_light_on=a["red_light_on"],
        agent_now=a["agent_now"],
    )


def _scene_from_record(record: dict, take) -> Scene:
    m = record["map"]
    lanes = tuple(
        Lane(
            lane["id"],
            lane["roadblock_id"],
            take("lane_polygon", lane["polygon"]),
            take("lane_centerline", lane["centerline"]),
            lane["speed_limit_mps"],
            tuple(lane["incoming"]),
            tuple(lane["outgoing"]),
            bool(lane["connector"]),
        )
        for lane in m["lanes"]
    )
    blocks = tuple(
        Roadblock(
            b["id"],
            take("block_polygon", b["polygon"]),
            tuple(b["lanes"]),
            tuple(b["incoming"]),
            tuple(b["outgoing"]),
            bool(b["connector"]),
        )
        for b in m["roadblocks"]
    )
    intersections = tuple(Area(a["id"], take("intersection_polygon", a["polygon"])) for a in m["intersections"])
    carparks = tuple(Area(a["id"], take("carpark_polygon", a["polygon"])) for a in m["carpark_areas"])
    arrays = {name: take(name, record["shapes"].get(name)) for name in ARRAY_FIELDS}
    if arrays["traffic_light_red"] is None:
        arrays["traffic_light_red"] = np.zeros((0, 0), bool)
    text = {name: record[name] for name in TEXT_FIELDS}
    for name in ("tags", "camera_paths", "agent_ids", "route_roadblock_ids", "traffic_light_ids"):
        text[name] = tuple(text[name])
    inputs = record.get("inputs")
    return Scene(
        map=MapData(lanes, blocks, intersections, carparks),
        frame_type=record.get("frame_type", "original"),  # format 2 held original frames only
        scoring_inputs=None if inputs is None else _inputs_from_record(inputs, take),
        **text,
        **arrays,
    ).validate()


def scenes_equal(a: Sequence[Scene], b: Sequence[Scene]) -> bool:
    """Field-by-field equality of two scene lists (arrays compared exactly)."""
    if len(a) != len(b):
        return False
    return all(_equal(x, y) for x, y in zip(a, b, strict=False))


def _equal(x, y) -> bool:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return x is not None and y is not None and np.asarray(x).shape == np.asarray(y).shape and np.array_equal(x, y)
    if isinstance(x, (tuple, list)):
        return (
            isinstance(y, (tuple, list)) and len(x) == len(y) and all(_equal(i, j) for i, j in zip(x, y, strict=False))
        )
    if hasattr(x, "__dataclass_fields__"):
        return type(x) is type(y) and all(_equal(getattr(x, f), getattr(y, f)) for f in x.__dataclass_fields__)
    return x == y
