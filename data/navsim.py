"""NAVSIM / OpenScene logs (one pickle per log, 2 Hz frames) + nuPlan maps -> `Scene`s, windowed
with the semantics of NAVSIM's `SceneFilter` (`navsim/common/dataloader.py` upstream).

Pickles are untrusted: `SafeUnpickler` allows only the builtins and numpy types the format needs
and refuses any other global before it can run. Paths come from arguments or NAVSIM's usual
environment variables: `OPENSCENE_DATA_ROOT` (logs under `navsim_logs/<split>/`), `NUPLAN_MAPS_ROOT`,
`NUPLAN_MAP_VERSION`.
"""

from __future__ import annotations

import io
import os
import pickle
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from navplan.data.constants import CATEGORIES
from navplan.data.geometry import absolute_to_relative, wrap_angle
from navplan.data.nuplan_map import (
    MAP_VERSION,
    NuPlanMapError,
    gpkg_path,
    map_root_from_env,
    open_map,
)
from navplan.data.scene import Scene, SceneError
from navplan.data.scene_source import UnknownSceneError

ALLOWED_GLOBALS = {
    ("builtins", name)
    for name in (
        "dict",
        "list",
        "tuple",
        "set",
        "frozenset",
        "str",
        "bytes",
        "bytearray",
        "int",
        "float",
        "bool",
        "complex",
        "slice",
        "range",
    )
} | {
    ("collections", "OrderedDict"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
}
STATIC = {CATEGORIES.index(k) for k in ("traffic_cone", "barrier", "czone_sign", "generic_object")}


class NavsimLogError(SceneError):
    """A NAVSIM log is missing, corrupt, unsafe or malformed; the message names the file."""


class SafeUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) not in ALLOWED_GLOBALS:
            raise pickle.UnpicklingError(f"global {module}.{name} is not allowed in a NAVSIM log")
        return super().find_class(module, name)


def read_log(path: str | Path) -> list[dict]:
    """The frame dicts of one log pickle; refuses any type outside `ALLOWED_GLOBALS`."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise NavsimLogError(f"{path}: no such log file") from None
    try:
        frames = SafeUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError as error:
        raise NavsimLogError(f"{path}: refused or corrupt pickle ({error})") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError) as error:
        raise NavsimLogError(f"{path}: truncated or corrupt pickle ({type(error).__name__}: {error})") from None
    if not isinstance(frames, list) or not all(isinstance(f, dict) for f in frames):
        raise NavsimLogError(f"{path}: expected a list of frame dicts, got {type(frames).__name__}")
    return frames


@dataclass(frozen=True)
class SceneFilter:
    """NAVSIM's `SceneFilter`: windows of `num_history + num_future` consecutive frames."""

    num_history_frames: int = 4
    num_future_frames: int = 10
    frame_interval: int | None = None  # None: non-overlapping windows; navtest / navtrain use 1
    has_route: bool = True
    max_scenes: int | None = None
    log_names: Sequence[str] | None = None
    tokens: Sequence[str] | None = None


def _yaw(q) -> float:
    w, x, y, z = (float(v) for v in q)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def _ego_state(frame: dict, where: str) -> np.ndarray:
    try:
        translation = np.asarray(frame["ego2global_translation"], dtype=np.float64)
        dynamic = np.asarray(frame["ego_dynamic_state"], dtype=np.float64)
        return np.array([translation[0], translation[1], _yaw(frame["ego2global_rotation"]), *dynamic[:4]])
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise NavsimLogError(f"{where}: frame {frame.get('token')!r} has a malformed ego state ({error})") from None


def _window_starts(count: int, f: SceneFilter) -> list[int]:
    length = f.num_history_frames + f.num_future_frames
    step = length if f.frame_interval is None else f.frame_interval
    return list(range(0, count - length + 1, step))


class NavsimLog:
    """One OpenScene log: frames in memory, scenes built per window on demand."""

    def __init__(self, path: str | Path, map_root: str | Path | None = None, map_version: str | None = None):
        self.path = Path(path)
        self.frames = read_log(self.path)
        if not self.frames:
            raise NavsimLogError(f"{self.path}: the log holds no frames")
        self.map_root = map_root_from_env(map_root)
        self.map_version = map_version or os.environ.get("NUPLAN_MAP_VERSION", MAP_VERSION)

    def scenes(self, scene_filter: SceneFilter = SceneFilter()) -> list[Scene]:
        out = []
        h = scene_filter.num_history_frames
        for start in _window_starts(len(self.frames), scene_filter):
            current = self.frames[start + h - 1]
            if scene_filter.log_names is not None and current.get("log_name") not in scene_filter.log_names:
                continue
            if scene_filter.tokens is not None and current.get("token") not in scene_filter.tokens:
                continue
            if scene_filter.has_route and not current.get("roadblock_ids"):
                continue
            out.append(self.scene(start, scene_filter))
            if scene_filter.max_scenes is not None and len(out) >= scene_filter.max_scenes:
                break
        return out

    def scene(self, start: int, scene_filter: SceneFilter = SceneFilter()) -> Scene:
        h, f = scene_filter.num_history_frames, scene_filter.num_future_frames
        frames = self.frames[start : start + h + f]
        where = str(self.path)
        j = h - 1
        current = frames[j]
        ego_states = np.stack([_ego_state(fr, where) for fr in frames[:h]])
        ego = ego_states[-1]
        future = np.stack([_ego_state(fr, where)[:3] for fr in frames[h:]]) if f else np.zeros((0, 3))
        location = str(current.get("map_location", ""))
        try:
            nuplan_map = open_map(str(gpkg_path(self.map_root, location, self.map_version)))
        except NuPlanMapError as error:
            raise NavsimLogError(f"{where}: frame {current.get('token')!r}: {error}") from None
        route = list(dict.fromkeys(str(r) for r in current.get("roadblock_ids") or []))
        agents = _agents(frames[j:], where)
        lights = _lights(frames[j:])
        previous = self.frames[start + j - 1] if start + j - 1 >= 0 else None
        command = np.asarray(current.get("driving_command", [0, 0, 0, 1]))
        cams = current.get("cams") or {}
        return Scene(
            token=str(current["token"]),
            log_name=str(current.get("log_name", self.path.stem)),
            map_name=gpkg_path(self.map_root, location, self.map_version).parent.parent.name,
            source="navsim",
            timestamp_us=int(current["timestamp"]),
            ego_times=np.arange(-h + 1, 1) * 0.5,
            ego_states=ego_states,
            **agents,
            map=nuplan_map.scene_map(ego[:2], route),
            route_roadblock_ids=tuple(route),
            traffic_light_ids=lights[0],
            traffic_light_red=lights[1],
            human_future=absolute_to_relative(ego[:3], future) if f else None,
            previous_ego=ego_states[-2].copy()
            if h > 1
            else (None if previous is None else _ego_state(previous, where)),
            previous_token=None if previous is None else str(previous["token"]),
            driving_command=int(np.argmax(command)) if command.size == 4 and command.any() else 3,
            tags=tuple(str(t) for t in current.get("tags", ()) or ()),
            camera_paths=tuple(
                str(c.get("data_path")) for c in cams.values() if isinstance(c, dict) and c.get("data_path")
            ),
            lidar_path=None if current.get("lidar_path") is None else str(current["lidar_path"]),
        ).validate()


def _agents(frames: list[dict], where: str) -> dict:
    """Boxes of keyframes 0..F (now first) in the global frame, tracked by track token."""
    steps = len(frames)
    records: dict[str, dict] = {}
    for k, frame in enumerate(frames):
        ego = _ego_state(frame, where)
        anns = frame.get("anns") or {}
        try:
            boxes = np.asarray(anns.get("gt_boxes", np.zeros((0, 7))), dtype=np.float64).reshape(-1, 7)
            names = [str(n) for n in anns.get("gt_names", [])]
            velocity = np.asarray(anns.get("gt_velocity_3d", np.zeros((len(boxes), 3))), dtype=np.float64).reshape(
                -1, 3
            )
            tracks = [str(t) for t in anns.get("track_tokens", [])]
        except (TypeError, ValueError) as error:
            raise NavsimLogError(f"{where}: frame {frame.get('token')!r} has malformed annotations ({error})") from None
        if not (len(boxes) == len(names) == len(velocity) == len(tracks)):
            raise NavsimLogError(
                f"{where}: frame {frame.get('token')!r}: gt_boxes, gt_names, gt_velocity_3d, track_tokens "
                f"differ in length"
            )
        c, s = np.cos(ego[2]), np.sin(ego[2])
        for box, name, v, track in zip(boxes, names, velocity, tracks, strict=False):
            if name not in CATEGORIES:
                continue  # 'ego' and unknown names are not agents
            record = records.setdefault(
                track,
                {
                    "category": CATEGORIES.index(name),
                    "size": box[3:6].copy(),
                    "poses": np.zeros((steps, 3)),
                    "velocity": np.zeros((steps, 2)),
                    "valid": np.zeros(steps, bool),
                },
            )
            record["poses"][k] = (
                ego[0] + c * box[0] - s * box[1],
                ego[1] + s * box[0] + c * box[1],
                wrap_angle(np.array(box[6] + ego[2])),
            )
            record["velocity"][k] = (c * v[0] - s * v[1], s * v[0] + c * v[1])
            record["valid"][k] = True
    ids = tuple(records)
    for record in records.values():
        if record["category"] in STATIC:
            record["velocity"][:] = 0.0
    return dict(
        agent_ids=ids,
        agent_categories=np.array([records[t]["category"] for t in ids], np.int64),
        agent_sizes=np.array([records[t]["size"] for t in ids], float).reshape(-1, 3),
        agent_times=np.arange(steps) * 0.5,
        agent_poses=np.array([records[t]["poses"] for t in ids], float).reshape(-1, steps, 3),
        agent_velocities=np.array([records[t]["velocity"] for t in ids], float).reshape(-1, steps, 2),
        agent_valid=np.array([records[t]["valid"] for t in ids], bool).reshape(-1, steps),
    )


def _lights(frames: list[dict]) -> tuple[tuple[str, ...], np.ndarray]:
    """Traffic lights (lane connector ids) and their red state per keyframe [L, T]."""
    ids: dict[str, None] = {}
    for frame in frames:
        for lane_connector, _ in frame.get("traffic_lights") or []:
            ids.setdefault(str(lane_connector))
    order = list(ids)
    red = np.zeros((len(order), len(frames)), bool)
    for k, frame in enumerate(frames):
        for lane_connector, is_red in frame.get("traffic_lights") or []:
            red[order.index(str(lane_connector)), k] = bool(is_red)
    return tuple(order), red


def log_paths(data_root: str | Path | None = None, split: str = "test") -> list[Path]:
    """`$OPENSCENE_DATA_ROOT/navsim_logs/<split>/*.pkl` (or every .pkl under a given folder)."""
    root = data_root or os.environ.get("OPENSCENE_DATA_ROOT")
    if not root:
        raise NavsimLogError("no OpenScene data root: pass a path or set OPENSCENE_DATA_ROOT")
    root = Path(root)
    if root.is_file():
        return [root]
    folder = root / "navsim_logs" / split if (root / "navsim_logs" / split).is_dir() else root
    paths = sorted(folder.glob("*.pkl"))
    if not paths:
        raise NavsimLogError(f"{folder}: no log pickles (*.pkl)")
    return paths


def load_navsim_scenes(
    data_root: str | Path | None = None,
    map_root: str | Path | None = None,
    split: str = "test",
    scene_filter: SceneFilter = SceneFilter(),
) -> list[Scene]:
    """Every scene of every log the filter admits; unknown filter tokens raise naming them."""
    scenes = []
    for path in log_paths(data_root, split):
        if scene_filter.log_names is not None and path.stem not in scene_filter.log_names:
            continue
        scenes += NavsimLog(path, map_root).scenes(scene_filter)
    if scene_filter.tokens is not None:
        missing = sorted(set(scene_filter.tokens) - {s.token for s in scenes})
        if missing:
            raise UnknownSceneError(f"unknown scene token(s) {missing[:5]} in the NAVSIM logs")
    return scenes
