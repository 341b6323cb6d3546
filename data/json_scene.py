"""Plain-JSON scenes, formats `navsim_ref_scene/1` and `/2`, read and written
(`tests/fixtures/vectors/README.md`; the schema: `docs/navsim_ref_scene.schema.json`).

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

from navplan.core.atomic import atomic_path
from navplan.data.constants import AGENT_HISTORY_TIMES, CATEGORIES, KEYFRAME_DT
from navplan.data.json_scene_schema import (
    EgoState,
    Map,
    SceneFile,
    SchemaError,
    decode_scene_file,
    read_json_object,
)
from navplan.data.scene import EGO_FIELDS, Area, Lane, MapData, Roadblock, Scene, SceneError, history_slots

FORMAT = "navsim_ref_scene/1"
FORMAT_WITH_HISTORY = "navsim_ref_scene/2"
_AGENT_KEYS = {"track_id", "type", "length", "width", "height", "states"}
_MODELLED = set(SceneFile.__struct_fields__) - {"log_name", "map_name"}  # those two are carried as they came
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
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise JsonSceneError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise JsonSceneError(f"{path}: a folder, not a scene JSON file") from None
    except UnicodeDecodeError as error:
        raise JsonSceneError(
            f"{path}: not UTF-8 text (byte {error.start}: {error.reason}), so not a scene JSON file"
        ) from None
    try:
        data = read_json_object(text)
    except json.JSONDecodeError as error:
        raise JsonSceneError(f"{path}: not valid JSON ({error})") from None
    except ValueError as error:  # a duplicate key
        raise JsonSceneError(f"{path}: {error}") from None
    except RecursionError:
        raise JsonSceneError(f"{path}: nests deeper than a scene file can (Python's recursion limit)") from None
    try:
        return parse_json_scene(data)
    except SceneError as error:
        raise JsonSceneError(f"{path}: {error}") from None


def parse_json_scene(data: dict) -> JsonScene:
    """A scene file's parsed JSON as a `JsonScene`: the schema first (types, ranges, required keys),
    then what it cannot say (the keyframe grid, increasing times), then `Scene.validate`."""
    _require(isinstance(data, dict), "<root>", "must be an object")
    try:
        file = decode_scene_file(data)
    except SchemaError as error:
        raise JsonSceneError(str(error)) from None
    with_history = file.format == FORMAT_WITH_HISTORY
    ego_times = np.array([h.t for h in file.ego_history] + [0.0])
    ego_states = np.array([_ego_values(h) for h in file.ego_history] + [_ego_values(file.ego)]).reshape(-1, 7)
    previous = file.previous_frame_ego
    previous_ego = None if previous is None else np.array(_ego_values(previous))

    times = np.arange(max([10, *(_grid(s.t) for a in file.agents for s in a.states if s.t >= 0)]) + 1) * KEYFRAME_DT
    num_agents, num_times = len(file.agents), len(times)
    poses = np.zeros((num_agents, num_times, 3))
    velocities = np.zeros((num_agents, num_times, 2))
    valid = np.zeros((num_agents, num_times), bool)
    past = len(AGENT_HISTORY_TIMES) if with_history else 0
    past_poses, past_velocities = np.zeros((num_agents, past, 3)), np.zeros((num_agents, past, 2))
    past_valid = np.zeros((num_agents, past), bool)
    categories = np.array([CATEGORIES.index(a.type) for a in file.agents], np.int64)
    sizes = np.array([[a.length, a.width, a.height or 0.0] for a in file.agents]).reshape(num_agents, 3)
    for i, agent in enumerate(file.agents):
        previous_k = -past - 1
        for j, state in enumerate(agent.states):
            at = f"agents[{i}].states[{j}].t"
            k = _keyframe(state.t, at, past)
            _require(k > previous_k, at, "must increase from state to state")
            previous_k = k
            pose, velocity = (state.x, state.y, state.heading), (state.vx, state.vy)
            if k < 0:  # a history keyframe
                past_poses[i, past + k], past_velocities[i, past + k], past_valid[i, past + k] = pose, velocity, True
            else:
                poses[i, k], velocities[i, k], valid[i, k] = pose, velocity, True
        _require(valid[i].any(), f"agents[{i}].states", "needs at least one state at t >= 0")
    raw_agents = data.get("agents", [])
    agent_extra = [{key: value for key, value in raw.items() if key not in _AGENT_KEYS} for raw in raw_agents]

    lights = file.traffic_lights
    light_red = np.array([[light.red] * num_times for light in lights], bool).reshape(len(lights), num_times)
    candidates = tuple(
        Candidate(
            c.name,
            np.array(c.poses, np.float64),
            None if c.previous_frame_poses is None else np.array(c.previous_frame_poses, np.float64),
        )
        for c in file.candidates
    )
    scene = Scene(
        token=file.name,
        log_name=file.name if file.log_name is None else file.log_name,
        map_name="json" if file.map_name is None else file.map_name,
        source="json",
        timestamp_us=file.timestamp_us,
        ego_times=ego_times,
        ego_states=ego_states,
        agent_ids=tuple(str(a.track_id) for a in file.agents),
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
        map=_map(file.map),
        route_roadblock_ids=tuple(str(r) for r in file.route_roadblock_ids),
        traffic_light_ids=tuple(str(light.lane_connector_id) for light in lights),
        traffic_light_red=light_red,
        human_future=None if file.human_trajectory is None else np.array(file.human_trajectory, np.float64),
        previous_ego=previous_ego,
        tags=tuple(file.tags),
    ).validate()
    extra = {key: value for key, value in data.items() if key not in _MODELLED}
    history = data.get("ego_history", [])
    history_keys = tuple(history[0].keys()) if history else ()
    flags = any("connector" in element for element in data["map"]["lanes"] + data["map"]["roadblocks"])
    absent = tuple(key for key in ("description", "tags") if key not in data)
    return JsonScene(scene, candidates, file.description, extra, tuple(agent_extra), history_keys, flags, absent)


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


def _ego_dict(state: np.ndarray) -> dict:
    return {key: float(value) for key, value in zip(EGO_FIELDS, state, strict=False)}


def _state_dict(t: float, pose: np.ndarray, velocity: np.ndarray) -> dict:
    return {
        "t": float(t),
        "x": float(pose[0]),
        "y": float(pose[1]),
        "heading": float(pose[2]),
        "vx": float(velocity[0]),
        "vy": float(velocity[1]),
    }


def _ego_values(state: EgoState) -> list[float]:
    return [getattr(state, key) for key in EGO_FIELDS]


def _grid(t: float) -> int:
    return int(round(t / KEYFRAME_DT))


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


def _map(file: Map) -> MapData:
    """The schema's map as navplan's (ids as text; numbers are read as their text)."""

    def ids(values) -> tuple[str, ...]:
        return tuple(str(v) for v in values)

    def points(values) -> np.ndarray:
        return np.array(values, np.float64).reshape(-1, 2)

    lanes = tuple(
        Lane(
            str(lane.id),
            str(lane.roadblock_id),
            points(lane.polygon),
            points(lane.centerline),
            lane.speed_limit_mps,
            ids(lane.incoming),
            ids(lane.outgoing),
            lane.connector,
        )
        for lane in file.lanes
    )
    blocks = tuple(
        Roadblock(str(b.id), points(b.polygon), ids(b.lanes), ids(b.incoming), ids(b.outgoing), b.connector)
        for b in file.roadblocks
    )
    intersections = tuple(Area(str(a.id), points(a.polygon)) for a in file.intersections)
    carparks = tuple(Area(str(a.id), points(a.polygon)) for a in file.carpark_areas)
    return MapData(lanes, blocks, intersections, carparks)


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
