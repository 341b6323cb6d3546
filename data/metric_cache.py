"""A NAVSIM metric cache (`metric_cache.pkl`) as a `Scene` that keeps the cache's own scoring inputs.

NAVSIM's `MetricCacheProcessor` writes one lzma-compressed pickle of its `MetricCache` per scene:
navsim v1.x a 7-field dataclass (ego state, PDM-Closed trajectory, a 10 Hz occupancy observation over
5 s, centreline, route lanes, drivable-area map), v2.x a 16-field one that adds the scene type, the
human trajectory, the past ego trajectory, the tracked objects and the map's name. Both are read here
without navsim or nuPlan (`nuplan_pickle`) and converted once into navplan's types:

- the scene's `ScoringInputs` hold what the scorer reads, exactly as the cache gives them: the ego's
  full state, PDM-Closed's poses (never planned again: EP is normalised by the cached trajectory, as
  in NAVSIM), the centreline, the route lanes, the drivable-area polygons with their layers, every
  agent box as the cache's polygon at each 10 Hz step, red lights per step (v2) and the past ego
  states (v2, for HC and the previous frame of EC);
- the scene itself carries what a policy observes: the ego now (and its past, v2), the agents at
  the cache's 10 Hz steps (v1 keeps velocities only at each track's first appearance, later ones are
  the centre's finite differences), the agents' 2 Hz past (v2), the map's polygons (a cache holds no
  lane centrelines: lanes carry none, and the observation masks its lane polylines), the human
  trajectory (v2 original frames).

A cache scores the NAVSIM version that wrote it (v1 -> PDMS, v2 -> EPDMS); every malformed field is a
`MetricCacheError` naming the file and the field, before any plan is scored.
"""

from __future__ import annotations

import contextlib
import gc
from dataclasses import dataclass
from pathlib import Path, PurePath

import numpy as np
import shapely

from navplan.data.constants import (
    CATEGORIES,
    EGO_FRONT_LENGTH,
    EGO_REAR_LENGTH,
    EGO_WIDTH,
    PLAN_INTERVAL_S,
    PLAN_POSES,
    SIM_DT,
    WHEEL_BASE,
)
from navplan.data.geometry import box_corners
from navplan.data.nuplan_pickle import NuplanPickleError, Record, load_lzma_pickle
from navplan.data.scene import (
    CARPARK_AREA,
    INTERSECTION,
    LANE,
    LANE_CONNECTOR,
    ROADBLOCK,
    Area,
    Lane,
    MapData,
    Rings,
    Roadblock,
    Scene,
    SceneError,
    ScoringInputs,
)

CACHE_FILE = "metric_cache.pkl"
V1_FIELDS = frozenset(
    {"file_path", "trajectory", "ego_state", "observation", "centerline", "route_lane_ids", "drivable_area_map"}
)
V2_FIELDS = V1_FIELDS | {
    "log_name",
    "timepoint",
    "scene_type",
    "human_trajectory",
    "past_human_trajectory",
    "past_detections_tracks",
    "current_tracked_objects",
    "future_tracked_objects",
    "map_parameters",
}
CACHE_VERSIONS = {V1_FIELDS: "v1", V2_FIELDS: "v2"}
"""The `MetricCache` layouts: navsim v1.0-v1.1 and v2.0-v2.2 (the v2 caches are scored as v2.2 scores them)."""
OBSERVATION_STEPS = {"v1": 51, "v2": 41}  # 10 Hz maps over 5 s (v1: 4 s plans + 1 s for TTC) and 4 s (v2)
LAYERS = {17: ROADBLOCK, 0: LANE, 11: LANE_CONNECTOR, 1: INTERSECTION, 15: CARPARK_AREA}
"""nuPlan `SemanticMapLayer` values in `PDMDrivableMap.from_simulation`'s map -> navplan's layer codes."""
AGENT_TYPES = {0, 1, 2}  # nuPlan TrackedObjectType: vehicle, pedestrian, bicycle (CATEGORIES' order 0..6)
RED_LIGHT_PREFIX = "red_light_"
PACIFICA = (EGO_WIDTH, EGO_FRONT_LENGTH, EGO_REAR_LENGTH, WHEEL_BASE)


class MetricCacheError(SceneError):
    """A metric cache that cannot be read or is malformed; the message names the file and the field."""


def read_metric_cache(path: str | Path) -> Scene:
    """The scene of one `metric_cache.pkl` (`<root>/<log_name>/<scenario_type>/<token>/metric_cache.pkl`),
    its token the folder's name; `MetricCacheError` for anything unreadable or malformed."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MetricCacheError(f"{path}: no such metric cache file") from None
    except (IsADirectoryError, PermissionError, OSError) as error:
        raise MetricCacheError(f"{path}: unreadable ({type(error).__name__}: {error})") from None
    with _collector_paused():
        try:
            tree = load_lzma_pickle(data)
        except NuplanPickleError as error:
            raise MetricCacheError(f"{path}: {error}") from None
        return _Converter(path).scene(tree)


@contextlib.contextmanager
def _collector_paused():
    """A cache unpickles into ~100k small objects that hold no reference cycles: the cyclic garbage
    collector, which their allocations set off again and again, would take longer than reading them."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


@dataclass
class _Agents:
    """Tracks over the observation's steps, in order of first appearance."""

    ids: list
    kinds: list  # nuPlan type value per track
    sizes: list  # (length, width, height)
    is_track: list  # an `Agent` (moves, has a velocity) rather than a `StaticObject`
    first_velocity: list
    corners: np.ndarray  # [A, S, 4, 2]
    poses: np.ndarray  # [A, S, 3] box centre and heading
    velocities: np.ndarray  # [A, S, 2]
    valid: np.ndarray  # [A, S]


class _Converter:
    """Reads one cache's record tree; every accessor names the field it failed on."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, message: str) -> MetricCacheError:
        return MetricCacheError(f"{self.path}: field {where}: {message}")

    # --- typed accessors -------------------------------------------------------------------------
    def record(self, value, where: str, *names: str) -> Record:
        if not isinstance(value, Record):
            raise self.fail(where, f"expected a {' or '.join(names)}, got {type(value).__name__}")
        if names and value.name not in names:
            raise self.fail(where, f"expected a {' or '.join(names)}, got {value.cls}")
        return value

    def get(self, record: Record, key: str, where: str):
        if key not in record.fields:
            raise self.fail(f"{where}.{key}", f"missing from the {record.name}")
        return record.fields[key]

    def arg(self, record: Record, index: int, where: str):
        if len(record.args) <= index:
            raise self.fail(where, f"the {record.name} has {len(record.args)} constructor arguments, expected more")
        return record.args[index]

    def number(self, value, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise self.fail(where, f"expected a number, got {type(value).__name__}")
        value = float(value)
        if not np.isfinite(value):
            raise self.fail(where, f"is {value} (NaN or inf)")
        return value

    def integer(self, value, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise self.fail(where, f"expected an integer, got {type(value).__name__}")
        return int(value)

    def text(self, value, where: str) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"expected a string, got {type(value).__name__}")
        return value

    def sequence(self, value, where: str) -> list:
        if isinstance(value, np.ndarray) and value.dtype == object and value.ndim == 1:
            return list(value)
        if not isinstance(value, (list, tuple)):
            raise self.fail(where, f"expected a list, got {type(value).__name__}")
        return list(value)

    def se2(self, value, where: str) -> tuple[float, float, float]:
        rec = self.record(value, where, "StateSE2")
        return tuple(self.number(self.get(rec, k, where), f"{where}.{k}") for k in ("x", "y", "heading"))

    def vector(self, value, where: str) -> tuple[float, float]:
        rec = self.record(value, where, "StateVector2D")
        return tuple(self.number(self.get(rec, k, where), f"{where}.{k}") for k in ("_x", "_y"))

    def time_us(self, value, where: str) -> int:
        return self.integer(self.get(self.record(value, where, "TimePoint"), "time_us", where), f"{where}.time_us")

    def enum(self, value, where: str, name: str) -> int:
        return self.integer(self.arg(self.record(value, where, name), 0, where), f"{where}.value")

    def polygon(self, value, where: str, corners: int | None = None) -> np.ndarray:
        """The exterior ring [N, 2] of a shapely Polygon without holes (closing point dropped)."""
        if not isinstance(value, shapely.Polygon):
            raise self.fail(where, f"expected a shapely Polygon, got {type(value).__name__}")
        if len(value.interiors):
            raise self.fail(where, "polygon with holes (NAVSIM's maps and boxes have none)")
        ring = shapely.get_coordinates(value.exterior)[:-1]
        if len(ring) < 3 or not np.all(np.isfinite(ring)):
            raise self.fail(where, f"polygon of {len(ring)} points or with NaN / inf coordinates")
        if corners is not None and len(ring) != corners:
            raise self.fail(where, f"expected a box of {corners} corners, got {len(ring)} points")
        return ring

    # --- nuPlan objects ----------------------------------------------------------------------------
    def ego_state(self, value, where: str) -> tuple[np.ndarray, int]:
        """NAVSIM's state array [11] (`ego_state_to_state_array`) and the time in us."""
        ego = self.record(value, where, "EgoState")
        footprint = self.record(self.get(ego, "_car_footprint", where), f"{where}._car_footprint", "CarFootprint")
        self.vehicle(self.get(footprint, "_vehicle_parameters", f"{where}._car_footprint"), where)
        if "rear_axle" in footprint.fields:  # nuPlan's cached property, pickled with the footprint
            x, y, heading = self.se2(footprint.fields["rear_axle"], f"{where}._car_footprint.rear_axle")
        else:
            cx, cy, heading = self.se2(self.get(footprint, "_center", where), f"{where}._car_footprint._center")
            distance = -((EGO_FRONT_LENGTH + EGO_REAR_LENGTH) / 2.0 - EGO_REAR_LENGTH)
            x, y = cx + distance * np.cos(heading), cy + distance * np.sin(heading)
        dynamic = self.record(
            self.get(ego, "_dynamic_car_state", where), f"{where}._dynamic_car_state", "DynamicCarState"
        )
        d = f"{where}._dynamic_car_state"
        velocity = self.vector(self.get(dynamic, "_rear_axle_velocity_2d", d), f"{d}._rear_axle_velocity_2d")
        accel = self.vector(self.get(dynamic, "_rear_axle_acceleration_2d", d), f"{d}._rear_axle_acceleration_2d")
        state = [
            x,
            y,
            heading,
            *velocity,
            *accel,
            self.number(self.get(ego, "_tire_steering_angle", where), f"{where}._tire_steering_angle"),
            self.number(self.get(dynamic, "_tire_steering_rate", d), f"{d}._tire_steering_rate"),
            self.number(self.get(dynamic, "_angular_velocity", d), f"{d}._angular_velocity"),
            self.number(self.get(dynamic, "_angular_acceleration", d), f"{d}._angular_acceleration"),
        ]
        return np.array(state), self.time_us(self.get(ego, "_time_point", where), f"{where}._time_point")

    def vehicle(self, value, where: str) -> None:
        """NAVSIM simulates the Pacifica only; a cache of another vehicle would be scored wrongly."""
        rec = self.record(value, f"{where}.vehicle_parameters", "VehicleParameters")
        got = tuple(self.number(self.arg(rec, i, where), f"{where}.vehicle_parameters") for i in (0, 1, 2, 4))
        if not np.allclose(got, PACIFICA, rtol=0, atol=1e-9):
            raise self.fail(
                f"{where}.vehicle_parameters",
                f"width, front length, rear length, wheel base {got}: navplan simulates the Pacifica {PACIFICA}",
            )

    def trajectory(self, value, where: str) -> tuple[np.ndarray, np.ndarray]:
        """(times us [N], states [N, 11]) of an `InterpolatedTrajectory` of ego states."""
        rec = self.record(value, where, "InterpolatedTrajectory")
        states = self.sequence(self.arg(rec, 0, where), f"{where}.trajectory")
        if len(states) < 2:
            raise self.fail(f"{where}.trajectory", f"needs at least 2 states, got {len(states)}")
        pairs = [self.ego_state(s, f"{where}.trajectory[{i}]") for i, s in enumerate(states)]
        times = np.array([t for _, t in pairs], dtype=np.int64)
        if np.any(np.diff(times) <= 0):
            raise self.fail(f"{where}.trajectory", "time points must increase")
        return times, np.stack([s for s, _ in pairs])

    def box(self, value, where: str) -> tuple[tuple[float, float, float], tuple[float, float, float], np.ndarray]:
        """(centre pose, (length, width, height), corners [4, 2]) of an `OrientedBox`."""
        rec = self.record(value, where, "OrientedBox")
        pose = self.se2(self.get(rec, "_center", where), f"{where}._center")
        size = tuple(self.number(self.get(rec, k, where), f"{where}.{k}") for k in ("_length", "_width", "_height"))
        if size[0] <= 0 or size[1] <= 0:
            raise self.fail(where, f"length and width must be positive, got {size[:2]}")
        if "geometry" in rec.fields:  # nuPlan's cached polygon, what NAVSIM's occupancy maps hold
            corners = self.polygon(rec.fields["geometry"], f"{where}.geometry", corners=4)
        else:
            corners = _box_corners(pose, size)
        return pose, size, corners

    def boxes(self, shapes: list, where: str, indices: list[int]) -> np.ndarray:
        """Corners [N, 4, 2] of box polygons, checked all at once (each one named if one is wrong)."""
        corners = _box_rings(shapes)
        if corners is not None:
            return corners
        return np.array([self.polygon(g, f"{where}[{i}]", 4) for i, g in zip(indices, shapes, strict=True)])

    def frame_objects(self, frame, where: str) -> list[dict]:
        """The tracked objects of one `DetectionsTracks` frame."""
        detections = self.record(frame, where, "DetectionsTracks")
        tracked = self.record(
            self.get(detections, "tracked_objects", where), f"{where}.tracked_objects", "TrackedObjects"
        )
        listed = self.sequence(self.get(tracked, "tracked_objects", where), f"{where}.tracked_objects")
        return self.tracked_objects(listed, f"{where}.tracked_objects")

    def tracked_objects(self, listed: list, where: str) -> list[dict]:
        """`tracked_object` of each of a frame's objects: read directly (most of a cache's load time is
        here), the checks done on all of them at once; any object the fast read cannot take is read by
        `tracked_object`, which names what is wrong with it."""
        try:
            out = [_fast_object(value) for value in listed]
        except (KeyError, TypeError, AttributeError, IndexError, ValueError):
            out = None
        if out is not None:
            numbers = np.array([(*o["pose"], *o["size"], *o["velocity"]) for o in out], dtype=np.float64)
            with_shape = [i for i, o in enumerate(out) if o["corners"] is not None]
            rings = _box_rings([out[i]["corners"] for i in with_shape])
            fine = rings is not None and (
                numbers.size == 0
                or (
                    np.all(np.isfinite(numbers))
                    and np.all(numbers[:, 3:5] > 0)
                    and all(0 <= o["kind"] < len(CATEGORIES) for o in out)
                    and all(o["is_track"] == (o["kind"] in AGENT_TYPES) for o in out)
                )
            )
            if fine:
                for i, ring in zip(with_shape, rings, strict=True):
                    out[i]["corners"] = ring
                for o in out:
                    if o["corners"] is None:
                        o["corners"] = _box_corners(o["pose"], o["size"])
                return out
        return [self.tracked_object(value, f"{where}[{i}]") for i, value in enumerate(listed)]

    def tracked_object(self, value, where: str) -> dict:
        rec = self.record(value, where, "Agent", "StaticObject")
        kind = self.enum(
            self.get(rec, "_tracked_object_type", where), f"{where}._tracked_object_type", "TrackedObjectType"
        )
        if not 0 <= kind < len(CATEGORIES):
            raise self.fail(f"{where}._tracked_object_type", f"type {kind} is not an agent or object type (0-6)")
        is_track = rec.name == "Agent"
        if is_track != (kind in AGENT_TYPES):
            raise self.fail(where, f"a {rec.name} of type {CATEGORIES[kind]}: NAVSIM writes agents as Agent only")
        metadata = self.record(self.get(rec, "_metadata", where), f"{where}._metadata", "SceneObjectMetadata")
        token = self.text(self.get(metadata, "track_token", f"{where}._metadata"), f"{where}._metadata.track_token")
        pose, size, corners = self.box(self.get(rec, "_box", where), f"{where}._box")
        velocity = self.vector(self.get(rec, "_velocity", where), f"{where}._velocity") if is_track else (0.0, 0.0)
        timestamp = metadata.fields.get("timestamp_us")
        return {
            "token": token,
            "kind": kind,
            "is_track": is_track,
            "pose": pose,
            "size": size,
            "corners": corners,
            "velocity": velocity,
            "timestamp_us": None if timestamp is None else self.integer(timestamp, f"{where}._metadata.timestamp_us"),
        }

    # --- the cache -----------------------------------------------------------------------------------
    def scene(self, tree) -> Scene:
        if not isinstance(tree, Record) or tree.name != "MetricCache":
            got = tree.cls if isinstance(tree, Record) else type(tree).__name__
            raise MetricCacheError(f"{self.path}: not a NAVSIM MetricCache (the pickle holds a {got})")
        fields = frozenset(tree.field_names())
        version = CACHE_VERSIONS.get(fields)
        if version is None:
            nearest = min(CACHE_VERSIONS, key=lambda known: len(known ^ fields))
            missing, unknown = sorted(nearest - fields), sorted(fields - nearest)
            label = "v1.x" if nearest == V1_FIELDS else "v2.x"
            raise MetricCacheError(
                f"{self.path}: a MetricCache of a layout this reader does not know (nearest: navsim {label}; "
                f"missing fields {missing}, unknown fields {unknown})"
            )
        f = tree.fields
        ego, t0 = self.ego_state(f["ego_state"], "ego_state")
        token = cache_token(self.path)
        log_name, scenario_type = self.layout(f["file_path"])
        if version == "v2":
            log_name = self.text(f["log_name"], "log_name")
            timepoint = self.time_us(f["timepoint"], "timepoint")
            if timepoint != t0:
                raise self.fail("timepoint", f"{timepoint} us differs from ego_state's time point {t0} us")
        pdm_times, pdm_states = self.trajectory(f["trajectory"], "trajectory")
        if pdm_times[0] > t0 or pdm_times[-1] < t0 + 4_000_000:
            raise self.fail("trajectory", "PDM-Closed's trajectory must cover the 4 s from now")
        centerline = self.centerline(f["centerline"])
        route = tuple(
            self.text(x, f"route_lane_ids[{i}]")
            for i, x in enumerate(self.sequence(f["route_lane_ids"], "route_lane_ids"))
        )
        drivable_ids, drivable_layers, drivable_rings = self.drivable(f["drivable_area_map"])
        steps = OBSERVATION_STEPS[version]
        observation = self.record(f["observation"], "observation", "PDMObservation")
        collided = self.sequence(
            self.get(observation, "_collided_track_ids", "observation"), "observation._collided_track_ids"
        )
        if collided:
            raise self.fail("observation._collided_track_ids", "must be empty, as NAVSIM's metric caching leaves it")
        agents = self.agents_v1(observation, steps) if version == "v1" else self.agents_v2(observation, steps)
        lights = self.red_lights(observation, steps) if version == "v2" else ((), [], np.zeros((0, 0), bool))
        history_times, history_states = np.zeros(0, np.int64), np.zeros((0, 11))
        human, frame_type, map_name, history, agent_now = None, "original", "unknown", None, None
        if version == "v2":
            history_times, history_states = self.trajectory(f["past_human_trajectory"], "past_human_trajectory")
            if history_times[-1] != t0:
                raise self.fail("past_human_trajectory", "must end at the current frame")
            frame_type = {0: "original", 1: "synthetic"}.get(self.enum(f["scene_type"], "scene_type", "SceneFrameType"))
            if frame_type is None:
                raise self.fail("scene_type", "must be ORIGINAL (0) or SYNTHETIC (1)")
            if f["human_trajectory"] is not None:
                human = self.human(f["human_trajectory"])
            parameters = self.record(f["map_parameters"], "map_parameters", "MapParameters")
            map_name = self.text(self.get(parameters, "map_name", "map_parameters"), "map_parameters.map_name")
            history = self.agent_history(f["past_detections_tracks"], agents.ids, t0)
            agent_now = self.current_agents(f["current_tracked_objects"], agents.ids)
        inputs = ScoringInputs(
            version=version,
            initial_state=ego,
            pdm_closed_times_us=pdm_times,
            pdm_closed_poses=pdm_states[:, :3].copy(),
            centerline=centerline,
            route_lane_ids=route,
            drivable_ids=drivable_ids,
            drivable_layers=drivable_layers,
            drivable_polygons=Rings.of(drivable_rings),
            agent_corners=agents.corners,
            agent_centroids=_centroids(agents.corners, agents.valid),
            history_times_us=history_times,
            history_states=history_states,
            red_light_ids=lights[0],
            red_light_polygons=Rings.of(lights[1]),
            red_light_on=lights[2],
            agent_now=agent_now,
        )
        ego_times, ego_states = np.zeros(1), ego[None, :7].copy()
        if len(history_times):
            ego_times = (history_times - t0) * 1e-6
            ego_states = history_states[:, :7].copy()
        previous = inputs.previous_frame(t0)
        scene = Scene(
            token=token,
            log_name=log_name,
            map_name=map_name,
            source="metric_cache",
            timestamp_us=int(t0),
            ego_times=ego_times,
            ego_states=ego_states,
            agent_ids=tuple(agents.ids),
            agent_categories=np.array(agents.kinds, dtype=np.int64),
            agent_sizes=np.array(agents.sizes, dtype=np.float64).reshape(-1, 3),
            agent_times=np.arange(steps) * SIM_DT,
            agent_poses=agents.poses,
            agent_velocities=agents.velocities,
            agent_valid=agents.valid,
            map=_map_data(drivable_ids, drivable_layers, drivable_rings),
            route_roadblock_ids=(),
            traffic_light_ids=tuple(lid[len(RED_LIGHT_PREFIX) :] for lid in lights[0]),
            traffic_light_red=lights[2],
            human_future=human,
            previous_ego=None if previous is None else previous[0][:7],
            tags=() if scenario_type in ("unknown", "") else (scenario_type,),
            frame_type=frame_type,
            scoring_inputs=inputs,
            **({} if history is None else history),
        )
        try:
            return scene.validate()
        except SceneError as error:
            raise MetricCacheError(f"{self.path}: {error}") from None

    def current_agents(self, value, ids: list) -> np.ndarray:
        """[A] which agents the log's current frame holds (`current_tracked_objects`, one frame)."""
        frames = self.sequence(value, "current_tracked_objects")
        if len(frames) != 1:
            raise self.fail("current_tracked_objects", f"expected one frame, got {len(frames)}")
        tokens = {obj["token"] for obj in self.frame_objects(frames[0], "current_tracked_objects[0]")}
        unknown = sorted(tokens - set(ids))
        if unknown:
            raise self.fail("current_tracked_objects", f"track {unknown[0]!r} is in no frame of the observation")
        return np.array([token in tokens for token in ids], dtype=bool)

    def layout(self, file_path) -> tuple[str, str]:
        """(log name, scenario type) of `<root>/<log>/<type>/<token>/metric_cache.pkl`: from the path
        NAVSIM wrote the cache to (`MetricCache.file_path`, relative to the cache root or absolute),
        else from the folders the file lies in."""
        parts = PurePath(str(file_path)).parts if isinstance(file_path, (str, PurePath)) else ()
        if len(parts) >= 4:
            return parts[-4], parts[-3]
        return self.path.parent.parent.parent.name, self.path.parent.parent.name

    def centerline(self, value) -> np.ndarray:
        rec = self.record(value, "centerline", "PDMPath")
        path = self.sequence(self.arg(rec, 0, "centerline"), "centerline.discrete_path")
        if len(path) < 2:
            raise self.fail("centerline.discrete_path", f"needs at least 2 poses, got {len(path)}")
        return np.array([self.se2(p, f"centerline.discrete_path[{i}]") for i, p in enumerate(path)])

    def drivable(self, value) -> tuple[tuple[str, ...], np.ndarray, list]:
        rec = self.record(value, "drivable_area_map", "PDMDrivableMap")
        where = "drivable_area_map"
        tokens = self.sequence(self.arg(rec, 0, where), f"{where}.tokens")
        types = self.sequence(self.arg(rec, 1, where), f"{where}.map_types")
        shapes = self.sequence(self.arg(rec, 2, where), f"{where}.geometries")
        if not len(tokens) == len(types) == len(shapes):
            raise self.fail(where, f"{len(tokens)} tokens, {len(types)} types and {len(shapes)} geometries")
        layers = []
        for i, kind in enumerate(types):
            code = self.enum(kind, f"{where}.map_types[{i}]", "SemanticMapLayer")
            if code not in LAYERS:
                raise self.fail(f"{where}.map_types[{i}]", f"layer {code} is not one NAVSIM's drivable map holds")
            layers.append(LAYERS[code])
        rings = [self.polygon(s, f"{where}.geometries[{i}]") for i, s in enumerate(shapes)]
        ids = tuple(self.text(t, f"{where}.tokens[{i}]") for i, t in enumerate(tokens))
        return ids, np.array(layers, dtype=np.int64), rings

    def occupancy(self, value, where: str) -> tuple[list, list]:
        rec = self.record(value, where, "PDMOccupancyMap")
        tokens = self.sequence(self.arg(rec, 0, where), f"{where}.tokens")
        shapes = self.sequence(self.arg(rec, 1, where), f"{where}.geometries")
        if len(tokens) != len(shapes):
            raise self.fail(where, f"{len(tokens)} tokens for {len(shapes)} geometries")
        return [self.text(t, f"{where}.tokens[{i}]") for i, t in enumerate(tokens)], shapes

    def _steps(self, items: list, where: str, steps: int) -> list:
        if len(items) < steps:
            raise self.fail(where, f"holds {len(items)} steps, NAVSIM's scorer reads {steps}")
        return items[:steps]

    def agents_v1(self, observation: Record, steps: int) -> _Agents:
        """v1.1: the occupancy maps' polygons per step, types and velocities from `_unique_objects`."""
        where = "observation"
        indices = self.sequence(self.get(observation, "_global_to_local_idcs", where), f"{where}._global_to_local_idcs")
        if [int(i) for i in indices[:steps]] != list(range(steps)):
            raise self.fail(f"{where}._global_to_local_idcs", "must map every 10 Hz step to its own map")
        maps = self._steps(
            self.sequence(self.get(observation, "_occupancy_maps", where), f"{where}._occupancy_maps"),
            f"{where}._occupancy_maps",
            steps,
        )
        unique = self.get(observation, "_unique_objects", where)
        if not isinstance(unique, dict):
            raise self.fail(f"{where}._unique_objects", f"expected a dict, got {type(unique).__name__}")
        objects = {
            self.text(k, f"{where}._unique_objects"): self.tracked_object(v, f"{where}._unique_objects[{k!r}]")
            for k, v in unique.items()
        }
        per_step = []
        for s, occupancy in enumerate(maps):
            tokens, shapes = self.occupancy(occupancy, f"{where}._occupancy_maps[{s}]")
            kept = [i for i, token in enumerate(tokens) if not token.startswith("red_light")]  # v1 holds no lights
            for i in kept:
                if tokens[i] not in objects:
                    raise self.fail(
                        f"{where}._occupancy_maps[{s}].tokens[{i}]", f"{tokens[i]!r} is not in _unique_objects"
                    )
            boxes = self.boxes([shapes[i] for i in kept], f"{where}._occupancy_maps[{s}].geometries", kept)
            per_step.append({tokens[i]: {"corners": box} for i, box in zip(kept, boxes, strict=True)})
        return self._tracks(per_step, objects, steps)

    def agents_v2(self, observation: Record, steps: int) -> _Agents:
        """v2.2: the detection tracks the log-replay policy hands the scorer (`observation.detections_tracks`)."""
        where = "observation._detections_tracks"
        frames = self._steps(
            self.sequence(self.get(observation, "_detections_tracks", "observation"), where), where, steps
        )
        objects, per_step = {}, []
        for s, frame in enumerate(frames):
            items = {}
            for obj in self.frame_objects(frame, f"{where}[{s}]"):
                if obj["token"] in items:
                    raise self.fail(f"{where}[{s}]", f"track {obj['token']!r} appears twice")
                objects.setdefault(obj["token"], obj)  # `unique_objects`: the first appearance
                items[obj["token"]] = obj
            per_step.append(items)
        return self._tracks(per_step, objects, steps)

    def _tracks(self, per_step: list[dict], objects: dict[str, dict], steps: int) -> _Agents:
        ids = list(dict.fromkeys(token for items in per_step for token in items))
        row = {token: a for a, token in enumerate(ids)}
        n = len(ids)
        corners, poses = np.zeros((n, steps, 4, 2)), np.zeros((n, steps, 3))
        velocities, valid = np.zeros((n, steps, 2)), np.zeros((n, steps), bool)
        has_velocity = np.zeros((n, steps), bool)
        for s, items in enumerate(per_step):
            for token, item in items.items():
                a = row[token]
                corners[a, s], valid[a, s] = item["corners"], True
                if "pose" in item:
                    poses[a, s], velocities[a, s], has_velocity[a, s] = item["pose"], item["velocity"], True
                else:  # v1: the box from its corners (centre, heading of the front-left minus rear-left edge)
                    fl, rl = item["corners"][0], item["corners"][1]
                    poses[a, s] = (*item["corners"].mean(axis=0), np.arctan2(fl[1] - rl[1], fl[0] - rl[0]))
        for a, token in enumerate(ids):
            first = int(np.argmax(valid[a]))
            obj = objects[token]
            if not has_velocity[a, first]:
                velocities[a, first], has_velocity[a, first] = obj["velocity"], True
            if obj["is_track"]:
                _fill_velocities(poses[a], velocities[a], valid[a], has_velocity[a])
        return _Agents(
            ids=ids,
            kinds=[objects[t]["kind"] for t in ids],
            sizes=[objects[t]["size"] for t in ids],
            is_track=[objects[t]["is_track"] for t in ids],
            first_velocity=[objects[t]["velocity"] for t in ids],
            corners=corners,
            poses=poses,
            velocities=velocities,
            valid=valid,
        )

    def red_lights(self, observation: Record, steps: int) -> tuple[tuple[str, ...], list, np.ndarray]:
        """v2.2's `_occupancy_maps_tl`: (token, polygon) of every on-route red light at each step."""
        where = "observation._occupancy_maps_tl"
        frames = self._steps(
            self.sequence(self.get(observation, "_occupancy_maps_tl", "observation"), where), where, steps
        )
        rings: dict[str, np.ndarray] = {}
        on: dict[str, set] = {}
        for s, frame in enumerate(frames):
            if not isinstance(frame, tuple) or len(frame) != 2:
                raise self.fail(f"{where}[{s}]", "expected a (tokens, polygons) pair")
            tokens = self.sequence(frame[0], f"{where}[{s}].tokens")
            shapes = self.sequence(frame[1], f"{where}[{s}].polygons")
            if len(tokens) != len(shapes):
                raise self.fail(f"{where}[{s}]", f"{len(tokens)} tokens for {len(shapes)} polygons")
            for i, (token, shape) in enumerate(zip(tokens, shapes, strict=True)):
                token = self.text(token, f"{where}[{s}].tokens[{i}]")
                if not token.startswith(RED_LIGHT_PREFIX):
                    raise self.fail(f"{where}[{s}].tokens[{i}]", f"{token!r} does not name a red light")
                ring = self.polygon(shape, f"{where}[{s}].polygons[{i}]")
                if token in rings and not np.array_equal(rings[token], ring):
                    raise self.fail(f"{where}[{s}].polygons[{i}]", f"{token!r} changes its polygon over time")
                rings.setdefault(token, ring)
                on.setdefault(token, set()).add(s)
        ids = tuple(rings)
        red = np.zeros((len(ids), steps), bool)
        for row, token in enumerate(ids):
            red[row, sorted(on[token])] = True
        return ids, [rings[t] for t in ids], red

    def human(self, value) -> np.ndarray:
        rec = self.record(value, "human_trajectory", "Trajectory")
        poses = self.get(rec, "poses", "human_trajectory")
        if not isinstance(poses, np.ndarray) or poses.shape != (PLAN_POSES, 3) or poses.dtype.kind != "f":
            shape = getattr(poses, "shape", type(poses).__name__)
            raise self.fail("human_trajectory.poses", f"expected {PLAN_POSES} x 3 floats, got {shape}")
        if not np.all(np.isfinite(poses)):
            raise self.fail("human_trajectory.poses", "holds NaN or inf")
        sampling = self.record(
            self.get(rec, "trajectory_sampling", "human_trajectory"),
            "human_trajectory.trajectory_sampling",
            "TrajectorySampling",
        )
        interval = self.number(
            self.get(sampling, "interval_length", "human_trajectory.trajectory_sampling"),
            "human_trajectory.trajectory_sampling.interval_length",
        )
        if abs(interval - PLAN_INTERVAL_S) > 1e-9:
            raise self.fail("human_trajectory.trajectory_sampling", f"interval {interval} s, NAVSIM plans at 0.5 s")
        return np.asarray(poses, dtype=np.float64).copy()

    def agent_history(self, value, ids: list, t0: int) -> dict:
        """v2's past detections (2 Hz, before now) of the tracks present in the observation."""
        where = "past_detections_tracks"
        frames = self.sequence(value, where)
        times, poses, velocities, valid = [], [], [], []
        for s, frame in enumerate(frames):
            objects = self.frame_objects(frame, f"{where}[{s}]")
            stamps = {o["timestamp_us"] for o in objects}
            if len(stamps) > 1 or None in stamps:
                raise self.fail(f"{where}[{s}]", "its objects must share one timestamp_us")
            if not objects:
                continue  # an empty past frame has no time to place it at
            stamp = stamps.pop()
            if stamp >= t0:
                raise self.fail(f"{where}[{s}]", f"timestamp {stamp} us is not before now ({t0} us)")
            by_token = {o["token"]: o for o in objects}
            times.append((stamp - t0) * 1e-6)
            poses.append([by_token[t]["pose"] if t in by_token else (0.0, 0.0, 0.0) for t in ids])
            velocities.append([by_token[t]["velocity"] if t in by_token else (0.0, 0.0) for t in ids])
            valid.append([t in by_token for t in ids])
        if not times:
            return {}
        order = np.argsort(times)
        if np.any(np.diff(np.array(times)[order]) <= 0):
            raise self.fail(where, "two past frames share a time")
        return {
            "agent_history_times": np.array(times)[order],
            "agent_history_poses": np.array(poses, dtype=np.float64)
            .reshape(len(times), len(ids), 3)[order]
            .transpose(1, 0, 2)
            .copy(),
            "agent_history_velocities": np.array(velocities, dtype=np.float64)
            .reshape(len(times), len(ids), 2)[order]
            .transpose(1, 0, 2)
            .copy(),
            "agent_history_valid": np.array(valid, dtype=bool).reshape(len(times), len(ids))[order].T.copy(),
        }


def cache_token(path: Path) -> str:
    """A cache's token: its folder's name, as NAVSIM's `MetricCacheLoader` reads it (`<token>/metric_cache.pkl`);
    a file of another name (taken out of the layout) is its own stem."""
    return path.parent.name if path.name == CACHE_FILE else path.stem


def _box_rings(shapes: list) -> np.ndarray | None:
    """Corners [N, 4, 2] of N box polygons (shapely Polygons of 4 corners, no holes, finite), checked in
    one vectorised pass; None if any is not one, for the caller to name it one by one."""
    if not shapes:
        return np.zeros((0, 4, 2))
    geometry = np.array(shapes, dtype=object)
    try:
        if not (
            np.all(shapely.get_type_id(geometry) == 3)
            and np.all(shapely.get_num_interior_rings(geometry) == 0)
            and np.all(shapely.get_num_coordinates(geometry) == 5)
        ):
            return None
    except TypeError:  # something that is not a geometry
        return None
    corners = shapely.get_coordinates(geometry).reshape(-1, 5, 2)[:, :4]
    return corners if np.all(np.isfinite(corners)) else None


def _box_corners(pose, size) -> np.ndarray:
    """`OrientedBox.all_corners` (FL, RL, RR, FR), term by term as nuPlan translates: a box whose
    polygon the cache did not keep."""
    x, y, h = pose
    half_length, half_width = size[0] / 2.0, size[1] / 2.0
    return box_corners(
        x, y, np.cos(h), np.sin(h), half_length, half_width, np.cos(h + np.pi / 2), np.sin(h + np.pi / 2)
    )[:4]


_AGENT, _STATIC = (f"nuplan.common.actor_state.{m}" for m in ("agent.Agent", "static_object.StaticObject"))


def _fast_object(value) -> dict:
    """A tracked object's fields read without checks (`_Converter.tracked_objects` checks them after)."""
    cls = value.cls
    if cls not in (_AGENT, _STATIC):
        raise TypeError(cls)
    f = value.__dict__
    box = f["_box"].__dict__
    center = box["_center"].__dict__
    metadata = f["_metadata"].__dict__
    token = metadata["track_token"]
    stamp = metadata.get("timestamp_us")
    kind = f["_tracked_object_type"].args[0]
    if not isinstance(token, str) or not isinstance(kind, int) or not (stamp is None or isinstance(stamp, int)):
        raise TypeError(token)
    velocity = f["_velocity"].__dict__ if cls == _AGENT else None
    return {
        "token": token,
        "kind": kind,
        "is_track": cls == _AGENT,
        "pose": (float(center["x"]), float(center["y"]), float(center["heading"])),
        "size": (float(box["_length"]), float(box["_width"]), float(box["_height"])),
        "corners": box.get("geometry"),
        "velocity": (0.0, 0.0) if velocity is None else (float(velocity["_x"]), float(velocity["_y"])),
        "timestamp_us": stamp,
    }


def _fill_velocities(poses: np.ndarray, velocities: np.ndarray, valid: np.ndarray, known: np.ndarray) -> None:
    """Velocities [S, 2] the cache does not hold (v1 after a track's first step): the centre's finite
    differences over its valid steps (forward, the last step backward)."""
    steps = np.flatnonzero(valid & ~known)
    present = np.flatnonzero(valid)
    for s in steps:
        later = present[present > s]
        earlier = present[present < s]
        a, b = (s, later[0]) if len(later) else (earlier[-1], s)
        velocities[s] = (poses[b, :2] - poses[a, :2]) / ((b - a) * SIM_DT)


def _centroids(corners: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Shapely's centroids [A, S, 2] of the boxes (what NAVSIM's collision test takes as the object's centre)."""
    out = np.zeros(corners.shape[:2] + (2,))
    if valid.any():
        out[valid] = shapely.get_coordinates(shapely.centroid(shapely.polygons(corners[valid])))
    return out


def _map_data(ids: tuple[str, ...], layers: np.ndarray, rings: list) -> MapData:
    """The drivable map's polygons as a `MapData` (no lane centrelines, links or roadblock membership)."""
    none = np.zeros((0, 2))
    lanes, blocks, intersections, carparks = [], [], [], []
    for token, layer, ring in zip(ids, layers, rings, strict=True):
        if layer in (LANE, LANE_CONNECTOR):
            lanes.append(Lane(token, "", ring, none, None, (), (), bool(layer == LANE_CONNECTOR)))
        elif layer == ROADBLOCK:
            blocks.append(Roadblock(token, ring, (), (), (), False))
        elif layer == INTERSECTION:
            intersections.append(Area(token, ring))
        else:
            carparks.append(Area(token, ring))
    return MapData(tuple(lanes), tuple(blocks), tuple(intersections), tuple(carparks))


def cache_root_relative(path: str | PurePath, root: Path) -> Path:
    """A path from NAVSIM's metadata CSV or `MetricCache.file_path`: absolute, or relative to the cache
    root or to the folder above it (NAVSIM writes the root's own name in front)."""
    path = Path(path)
    if path.is_absolute():
        return path
    for base in (root, root.parent):
        if (base / path).exists():
            return base / path
    return root / path
