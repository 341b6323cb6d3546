"""Plain-JSON scenes, formats `navsim_ref_scene/1` (`spec/vectors/README.md`) and `/2`, read and written.

Version 2 adds agent history: an agent's `states` may start before now, at -2.0, -1.5, -1.0 and
-0.5 s. Version 1 files still read, and a scene without agent history is written as version 1.

A file holds one scene plus candidate plans. Reading gives a `JsonScene`; writing it back gives
the same JSON object (keys the format does not model are carried in `extra`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navplan.envs.atomic import atomic_path
from navplan.envs.constants import AGENT_HISTORY_TIMES, CATEGORIES, KEYFRAME_DT, PLAN_POSES
from navplan.envs.scene import EGO_FIELDS, Area, Lane, MapData, Roadblock, Scene, SceneError, history_slots

FORMAT = "navsim_ref_scene/1"
FORMAT_WITH_HISTORY = "navsim_ref_scene/2"
_AGENT_KEYS = {"track_id", "type", "length", "width", "height", "states"}
MAX_AGENT_TIME_S = 10.0  # agent states lie on the 0.5 s keyframe grid from 0 to here (NAVSIM's logs: 0 ... 5 s)


@dataclass(frozen=True)
class Candidate:
    """A plan to score: 8 ego-frame poses, and optionally the plan made at the previous frame."""

    name: str
    poses: np.ndarray  # [8, 3]
    previous_poses: np.ndarray | None = None  # [8, 3] in the previous frame's ego frame


@dataclass(frozen=True)
class JsonScene:
    scene: Scene
    candidates: tuple[Candidate, ...]
    description: str = ""
    extra: dict = field(default_factory=dict)  # top-level keys outside the format
    agent_extra: tuple[dict, ...] = ()  # per-agent keys outside the format
    ego_history_keys: tuple[str, ...] = ()
    map_connector_flags: bool = True  # whether the file spelled out `connector` on map elements
    absent_keys: tuple[str, ...] = ()  # optional keys the file left out (written back left out)


class JsonSceneError(SceneError):
    """A JSON scene file is malformed; the message names the file and the key."""


def load_json_scene(path: str | os.PathLike) -> JsonScene:
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as handle:
            data = json.load(handle)
    except FileNotFoundError:
        raise JsonSceneError(f"{path}: no such file") from None
    except json.JSONDecodeError as error:
        raise JsonSceneError(f"{path}: not valid JSON ({error})") from None
    try:
        return parse_json_scene(data)
    except JsonSceneError as error:
        raise JsonSceneError(f"{path}: {error}") from None
    except SceneError as error:
        raise JsonSceneError(f"{path}: {error}") from None


def parse_json_scene(data: dict) -> JsonScene:
    _require(isinstance(data, dict), "<root>", "must be an object")
    formats = (FORMAT, FORMAT_WITH_HISTORY)
    _require(data.get("format") in formats, "format", f"must be one of {formats}, got {data.get('format')!r}")
    with_history = data["format"] == FORMAT_WITH_HISTORY
    name = _get(data, "name", str)
    ego = _ego_state(_get(data, "ego", dict), "ego")
    history = _get(data, "ego_history", list, default=[])
    history_times = [float(_get(state, "t", (int, float), f"ego_history[{i}]")) for i, state in enumerate(history)]
    history_states = [_ego_state(state, f"ego_history[{i}]") for i, state in enumerate(history)]
    ego_times = np.array(history_times + [0.0])
    ego_states = np.array(history_states + [ego]).reshape(-1, 7)
    previous = data.get("previous_frame_ego")
    previous_ego = None if previous is None else np.array(_ego_state(previous, "previous_frame_ego"))

    agents = _get(data, "agents", list, default=[])
    times = _agent_times(agents)
    num_agents, num_times = len(agents), len(times)
    poses = np.zeros((num_agents, num_times, 3))
    velocities = np.zeros((num_agents, num_times, 2))
    valid = np.zeros((num_agents, num_times), bool)
    past = len(AGENT_HISTORY_TIMES) if with_history else 0
    past_poses, past_velocities = np.zeros((num_agents, past, 3)), np.zeros((num_agents, past, 2))
    past_valid = np.zeros((num_agents, past), bool)
    categories = np.zeros(num_agents, np.int64)
    sizes = np.zeros((num_agents, 3))
    ids, agent_extra = [], []
    for i, agent in enumerate(agents):
        where = f"agents[{i}]"
        _require(isinstance(agent, dict), where, "must be an object")
        ids.append(str(_get(agent, "track_id", (str, int), where)))
        kind = _get(agent, "type", str, where)
        _require(kind in CATEGORIES, f"{where}.type", f"unknown category {kind!r} (known: {CATEGORIES})")
        categories[i] = CATEGORIES.index(kind)
        for key in ("length", "width"):
            _require(
                _finite_number(_get(agent, key, (int, float), where), f"{where}.{key}") > 0,
                f"{where}.{key}",
                "must be positive",
            )
        height = agent.get("height")
        _require(
            height is None or (isinstance(height, (int, float)) and not isinstance(height, bool)),
            f"{where}.height",
            "must be a number",
        )
        sizes[i] = [agent["length"], agent["width"], float("nan") if height is None else height]
        previous = -past - 1
        for j, state in enumerate(_get(agent, "states", list, where)):
            at = f"{where}.states[{j}]"
            k = _keyframe(_get(state, "t", (int, float), at), f"{at}.t", past)
            _require(k > previous, f"{at}.t", "must increase from state to state")
            previous = k
            pose = [_finite_number(_get(state, key, (int, float), at), f"{at}.{key}") for key in ("x", "y", "heading")]
            velocity = [
                _finite_number(_get(state, key, (int, float), at, default=0.0), f"{at}.{key}") for key in ("vx", "vy")
            ]
            if k < 0:  # a history keyframe
                past_poses[i, past + k], past_velocities[i, past + k], past_valid[i, past + k] = pose, velocity, True
            else:
                poses[i, k], velocities[i, k], valid[i, k] = pose, velocity, True
        _require(valid[i].any(), f"{where}.states", "needs at least one state")
        agent_extra.append({key: value for key, value in agent.items() if key not in _AGENT_KEYS})
    sizes[np.isnan(sizes)] = 0.0

    lights = _get(data, "traffic_lights", list, default=[])
    light_ids = tuple(
        str(_get(light, "lane_connector_id", (str, int), f"traffic_lights[{i}]")) for i, light in enumerate(lights)
    )
    light_red = np.array([[bool(light.get("red", False))] * num_times for light in lights], bool).reshape(
        len(lights), num_times
    )

    human = data.get("human_trajectory")
    candidates = tuple(
        Candidate(
            name=str(_get(c, "name", str, f"candidates[{i}]")),
            poses=_poses(_get(c, "poses", list, f"candidates[{i}]"), f"candidates[{i}].poses", exactly=PLAN_POSES),
            previous_poses=None
            if c.get("previous_frame_poses") is None
            else _poses(c["previous_frame_poses"], f"candidates[{i}].previous_frame_poses", exactly=PLAN_POSES),
        )
        for i, c in enumerate(_get(data, "candidates", list, default=[]))
    )
    scene = Scene(
        token=name,
        log_name=str(data.get("log_name", name)),
        map_name=str(data.get("map_name", "json")),
        source="json",
        timestamp_us=int(_get(data, "timestamp_us", int, default=10_000_000)),
        ego_times=ego_times,
        ego_states=ego_states,
        agent_ids=tuple(ids),
        agent_categories=categories,
        agent_sizes=sizes,
        agent_times=times,
        agent_poses=poses,
        agent_velocities=velocities,
        agent_valid=valid,
        agent_history_times=np.array(AGENT_HISTORY_TIMES) if with_history else None,
        agent_history_poses=past_poses if with_history else None,
        agent_history_velocities=past_velocities if with_history else None,
        agent_history_valid=past_valid if with_history else None,
        map=_map(_get(data, "map", dict)),
        route_roadblock_ids=tuple(str(r) for r in _get(data, "route_roadblock_ids", list)),
        traffic_light_ids=light_ids,
        traffic_light_red=light_red,
        human_future=None if human is None else _poses(human, "human_trajectory", at_least=PLAN_POSES),
        previous_ego=previous_ego,
        tags=tuple(str(t) for t in data.get("tags", [])),
    ).validate()
    known = {
        "format",
        "name",
        "description",
        "tags",
        "timestamp_us",
        "velocity_frame",
        "vehicle",
        "ego",
        "ego_history",
        "previous_frame_ego",
        "candidates",
        "human_trajectory",
        "agents",
        "map",
        "route_roadblock_ids",
        "traffic_lights",
    }
    extra = {key: value for key, value in data.items() if key not in known}
    for key in ("velocity_frame", "vehicle"):
        if key in data:
            extra[key] = data[key]
    history_keys = tuple(history[0].keys()) if history else ()
    flags = any("connector" in lane for lane in data["map"]["lanes"] + data["map"]["roadblocks"])
    absent = tuple(key for key in ("description", "tags") if key not in data)
    return JsonScene(
        scene, candidates, str(data.get("description", "")), extra, tuple(agent_extra), history_keys, flags, absent
    )


def json_scene_to_dict(item: JsonScene) -> dict:
    """The inverse of `parse_json_scene`."""
    scene = item.scene
    out: dict[str, Any] = {
        "format": FORMAT_WITH_HISTORY if history_slots(scene, AGENT_HISTORY_TIMES) else FORMAT,
        "name": scene.token,
        "description": item.description,
        "tags": list(scene.tags),
    }
    out["timestamp_us"] = scene.timestamp_us
    for key in ("velocity_frame", "vehicle"):
        if key in item.extra:
            out[key] = item.extra[key]
    out["ego"] = _ego_dict(scene.ego_states[-1])
    out["ego_history"] = [
        {"t": float(t), **_ego_dict(s)} for t, s in zip(scene.ego_times[:-1], scene.ego_states[:-1], strict=False)
    ]
    if scene.previous_ego is not None:
        out["previous_frame_ego"] = {"t": -0.5, **_ego_dict(scene.previous_ego)}
    out["map"] = _map_dict(scene.map, item.map_connector_flags)
    out["route_roadblock_ids"] = list(scene.route_roadblock_ids)
    out["traffic_lights"] = [
        {"lane_connector_id": lid, "red": bool(red[0]) if red.size else False}
        for lid, red in zip(scene.traffic_light_ids, scene.traffic_light_red, strict=False)
    ]
    agents = []
    for i, track in enumerate(scene.agent_ids):
        agent = {
            "track_id": track,
            "type": CATEGORIES[scene.agent_categories[i]],
            "length": float(scene.agent_sizes[i, 0]),
            "width": float(scene.agent_sizes[i, 1]),
            "height": float(scene.agent_sizes[i, 2]),
        }
        past = [
            _state_dict(
                AGENT_HISTORY_TIMES[slot], scene.agent_history_poses[i, k], scene.agent_history_velocities[i, k]
            )
            for slot, k in history_slots(scene, AGENT_HISTORY_TIMES)
            if scene.agent_history_valid[i, k]
        ]
        agent["states"] = past + [
            _state_dict(scene.agent_times[k], scene.agent_poses[i, k], scene.agent_velocities[i, k])
            for k in np.flatnonzero(scene.agent_valid[i])
        ]
        if i < len(item.agent_extra):
            agent.update(item.agent_extra[i])
        agents.append(agent)
    out["agents"] = agents
    if scene.human_future is not None:
        out["human_trajectory"] = scene.human_future.tolist()
    candidates = []
    for c in item.candidates:
        entry: dict[str, Any] = {"name": c.name, "poses": c.poses.tolist()}
        if c.previous_poses is not None:
            entry["previous_frame_poses"] = c.previous_poses.tolist()
        candidates.append(entry)
    out["candidates"] = candidates
    out.update({k: v for k, v in item.extra.items() if k not in ("velocity_frame", "vehicle")})
    for key in item.absent_keys:
        out.pop(key, None)
    return out


def write_json_scene(item: JsonScene, path: str | os.PathLike) -> None:
    """Write atomically: a crash mid-write never leaves a half-written file behind."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as stream:
        json.dump(json_scene_to_dict(item), stream)


def _require(ok: bool, key: str, message: str) -> None:
    if not ok:
        raise JsonSceneError(f"key {key!r}: {message}")


_MISSING = object()


def _get(obj: dict, key: str, kind, where: str = "", default: Any = _MISSING) -> Any:
    name = f"{where}.{key}" if where else key
    _require(isinstance(obj, dict), where or "<root>", "must be an object")
    if key not in obj:
        _require(default is not _MISSING, name, "is missing")
        return default
    value = obj[key]
    _require(
        isinstance(value, kind) and not isinstance(value, bool), name, f"has the wrong type {type(value).__name__}"
    )
    return value


def _ego_state(obj: dict, where: str) -> list[float]:
    values = [
        float(_get(obj, key, (int, float), where, default=0.0 if key in ("vy", "ax", "ay") else _MISSING))
        for key in EGO_FIELDS
    ]
    _require(all(np.isfinite(values)), where, "holds NaN or inf")
    return values


def _ego_dict(state: np.ndarray) -> dict:
    return {key: float(value) for key, value in zip(EGO_FIELDS, state, strict=False)}


def _poses(value: list, where: str, exactly: int | None = None, at_least: int = 1) -> np.ndarray:
    """[N, 3] finite poses; a plan has exactly 8 (4 s at 0.5 s), a human trajectory at least 8."""
    try:
        poses = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise JsonSceneError(f"key {where!r}: must be a list of [x, y, heading]") from None
    _require(poses.ndim == 2 and poses.shape[1] == 3, where, f"must be [N, 3], got shape {poses.shape}")
    if exactly is not None:
        _require(
            len(poses) == exactly, where, f"must hold exactly {exactly} poses (0.5 s apart over 4 s), got {len(poses)}"
        )
    _require(len(poses) >= at_least, where, f"must hold at least {at_least} poses, got {len(poses)}")
    _require(bool(np.all(np.isfinite(poses))), where, "holds NaN or inf")
    return poses


def _finite_number(value, where: str = "") -> float:
    _require(
        isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value),
        where or "value",
        f"must be a finite number, got {value!r}",
    )
    return float(value)


def _state_dict(t: float, pose: np.ndarray, velocity: np.ndarray) -> dict:
    return {
        "t": float(t),
        "x": float(pose[0]),
        "y": float(pose[1]),
        "heading": float(pose[2]),
        "vx": float(velocity[0]),
        "vy": float(velocity[1]),
    }


def _keyframe(t: float, where: str, past: int = 0) -> int:
    """The index of an agent state's time on the 0.5 s keyframe grid (-past ... MAX_AGENT_TIME_S);
    negative for the `past` history keyframes of a version-2 file."""
    earliest = -past * KEYFRAME_DT if past else 0.0
    _require(
        np.isfinite(t) and earliest - 1e-9 <= t <= MAX_AGENT_TIME_S,
        where,
        f"must lie in [{earliest:g}, {MAX_AGENT_TIME_S}] s, got {t!r}",
    )
    k = int(round(t / KEYFRAME_DT))
    _require(abs(k * KEYFRAME_DT - t) < 1e-6, where, f"must lie on the {KEYFRAME_DT} s keyframe grid, got {t!r}")
    return k


def _agent_times(agents: list) -> np.ndarray:
    """The keyframe grid up to the latest agent state (at least 5 s); bad times are refused by name later."""
    last = 0
    for agent in agents:
        states = agent.get("states", []) if isinstance(agent, dict) else []
        for state in states if isinstance(states, list) else []:
            t = state.get("t") if isinstance(state, dict) else None
            if isinstance(t, (int, float)) and np.isfinite(t) and 0 <= t <= MAX_AGENT_TIME_S:
                last = max(last, int(round(t / KEYFRAME_DT)))
    return np.arange(max(last, 10) + 1) * KEYFRAME_DT


def _ids(value, where: str) -> tuple[str, ...]:
    """Connected lane / roadblock ids: a list of ids (numbers are read as their text)."""
    _require(
        isinstance(value, list) and all(isinstance(x, (str, int)) and not isinstance(x, bool) for x in value),
        where,
        f"must be a list of ids, got {value!r}",
    )
    return tuple(str(x) for x in value)


def _points(value: list, where: str, at_least: int) -> np.ndarray:
    """[N, 2] finite points, N >= `at_least` (3 for a polygon ring, 2 for a centreline)."""
    try:
        points = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise JsonSceneError(f"key {where!r}: must be a list of [x, y]") from None
    _require(
        points.ndim == 2 and points.shape[1] == 2 and len(points) >= at_least,
        where,
        f"must be [N>={at_least}, 2], got {points.shape}",
    )
    _require(bool(np.all(np.isfinite(points))), where, "holds NaN or inf")
    return points


def _ring(value: list, where: str) -> np.ndarray:
    return _points(value, where, 3)


def _centerline(value: list, where: str) -> np.ndarray:
    return _points(value, where, 2)


def _speed_limit(value, where: str) -> float:
    _require(_finite_number(value, where) >= 0, where, f"must be a finite number >= 0 (m/s) or null, got {value!r}")
    return float(value)


def _map(obj: dict) -> MapData:
    lanes = tuple(
        Lane(
            id=str(_get(lane, "id", (str, int), f"map.lanes[{i}]")),
            roadblock_id=str(_get(lane, "roadblock_id", (str, int), f"map.lanes[{i}]")),
            polygon=_ring(_get(lane, "polygon", list, f"map.lanes[{i}]"), f"map.lanes[{i}].polygon"),
            centerline=_centerline(_get(lane, "centerline", list, f"map.lanes[{i}]"), f"map.lanes[{i}].centerline"),
            speed_limit_mps=None
            if lane.get("speed_limit_mps") is None
            else _speed_limit(lane["speed_limit_mps"], f"map.lanes[{i}].speed_limit_mps"),
            incoming=_ids(lane.get("incoming", []), f"map.lanes[{i}].incoming"),
            outgoing=_ids(lane.get("outgoing", []), f"map.lanes[{i}].outgoing"),
            connector=bool(lane.get("connector", False)),
        )
        for i, lane in enumerate(_get(obj, "lanes", list, "map"))
    )
    blocks = tuple(
        Roadblock(
            id=str(_get(block, "id", (str, int), f"map.roadblocks[{i}]")),
            polygon=_ring(_get(block, "polygon", list, f"map.roadblocks[{i}]"), f"map.roadblocks[{i}].polygon"),
            lanes=_ids(block.get("lanes", []), f"map.roadblocks[{i}].lanes"),
            incoming=_ids(block.get("incoming", []), f"map.roadblocks[{i}].incoming"),
            outgoing=_ids(block.get("outgoing", []), f"map.roadblocks[{i}].outgoing"),
            connector=bool(block.get("connector", False)),
        )
        for i, block in enumerate(_get(obj, "roadblocks", list, "map"))
    )
    areas = {
        key: tuple(
            Area(
                str(_get(a, "id", (str, int), f"map.{key}[{i}]")),
                _ring(_get(a, "polygon", list, f"map.{key}[{i}]"), f"map.{key}[{i}].polygon"),
            )
            for i, a in enumerate(_get(obj, key, list, "map", default=[]))
        )
        for key in ("intersections", "carpark_areas")
    }
    return MapData(lanes, blocks, areas["intersections"], areas["carpark_areas"])


def _map_dict(data: MapData, connector_flags: bool) -> dict:
    out = {
        "lanes": [
            {
                "id": lane.id,
                "roadblock_id": lane.roadblock_id,
                "polygon": lane.polygon.tolist(),
                "centerline": lane.centerline.tolist(),
                "speed_limit_mps": lane.speed_limit_mps,
                "incoming": list(lane.incoming),
                "outgoing": list(lane.outgoing),
                "connector": lane.connector,
            }
            for lane in data.lanes
        ],
        "roadblocks": [
            {
                "id": block.id,
                "polygon": block.polygon.tolist(),
                "lanes": list(block.lanes),
                "incoming": list(block.incoming),
                "outgoing": list(block.outgoing),
                "connector": block.connector,
            }
            for block in data.roadblocks
        ],
        "intersections": [{"id": a.id, "polygon": a.polygon.tolist()} for a in data.intersections],
        "carpark_areas": [{"id": a.id, "polygon": a.polygon.tolist()} for a in data.carpark_areas],
    }
    if not connector_flags:
        for element in out["lanes"] + out["roadblocks"]:
            del element["connector"]
    return out
