"""`Scene`: what one recorded (or generated) driving frame holds, as frozen arrays.

A scene is the one object every package shares. It keeps the log's own 2 Hz keyframes; the
10 Hz interpolation NAVSIM's scorer needs lives in the scoring cache (`envs.scoring.cache`).
Coordinates are global map metres; the ego reference point is the rear axle; ego velocity and
acceleration are in the ego body frame; agent boxes are given at their centre with global-frame
velocity (NAVSIM's conventions, `spec/navsim_data.md`).
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field

import numpy as np

from navplan.envs.constants import CATEGORIES
from navplan.envs.fingerprint import feed_array

EGO_FIELDS = ("x", "y", "heading", "vx", "vy", "ax", "ay")
COMMANDS = ("left", "straight", "right", "unknown")
SOURCES = ("navsim", "synthetic", "av2", "highway", "json")


class SceneError(ValueError):
    """A scene (or a file holding one) is malformed; the message names the field."""


@dataclass(frozen=True)
class Lane:
    """A lane or lane connector: polygon, centreline in driving direction, graph links."""

    id: str
    roadblock_id: str
    polygon: np.ndarray  # [N, 2] exterior ring
    centerline: np.ndarray  # [M, 2]
    speed_limit_mps: float | None
    incoming: tuple[str, ...]
    outgoing: tuple[str, ...]
    connector: bool


@dataclass(frozen=True)
class Roadblock:
    """A roadblock (lane group) or roadblock connector (inside an intersection)."""

    id: str
    polygon: np.ndarray  # [N, 2]
    lanes: tuple[str, ...]
    incoming: tuple[str, ...]
    outgoing: tuple[str, ...]
    connector: bool


@dataclass(frozen=True)
class Area:
    """An intersection or carpark polygon."""

    id: str
    polygon: np.ndarray  # [N, 2]


@dataclass(frozen=True)
class MapData:
    """The vector map around a scene (nuPlan's semantic layers that NAVSIM's scorer reads)."""

    lanes: tuple[Lane, ...]
    roadblocks: tuple[Roadblock, ...]
    intersections: tuple[Area, ...] = ()
    carpark_areas: tuple[Area, ...] = ()

    def lane_by_id(self) -> dict[str, Lane]:
        return {lane.id: lane for lane in self.lanes}

    def roadblock_by_id(self) -> dict[str, Roadblock]:
        return {block.id: block for block in self.roadblocks}


@dataclass(frozen=True)
class Scene:
    """One frame of a log: ego history, agents over the future keyframes, map, route.

    Shapes: H ego frames (the last is now, t = 0), T agent keyframes (t = 0 first), A agents,
    L traffic lights, P agent history keyframes (before now; absent where the source has none).
    Times are seconds relative to now.
    """

    token: str
    log_name: str
    map_name: str
    source: str
    timestamp_us: int
    ego_times: np.ndarray  # [H] seconds, increasing, last == 0
    ego_states: np.ndarray  # [H, 7] x, y, heading, vx, vy, ax, ay
    agent_ids: tuple[str, ...]
    agent_categories: np.ndarray  # [A] int index into CATEGORIES
    agent_sizes: np.ndarray  # [A, 3] length, width, height
    agent_times: np.ndarray  # [T] seconds, 0, 0.5, ...
    agent_poses: np.ndarray  # [A, T, 3] centre x, y, heading
    agent_velocities: np.ndarray  # [A, T, 2] global vx, vy
    agent_valid: np.ndarray  # [A, T] bool
    map: MapData
    route_roadblock_ids: tuple[str, ...]
    traffic_light_ids: tuple[str, ...] = ()
    traffic_light_red: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))  # [L, T]
    agent_occluded: np.ndarray | None = None  # [A] hidden from the ego at t = 0 (line of sight)
    human_future: np.ndarray | None = None  # [F, 3] ego-frame poses at 0.5 s
    previous_ego: np.ndarray | None = None  # [7] ego state of the previous frame (-0.5 s)
    previous_token: str | None = None
    driving_command: int = 3
    tags: tuple[str, ...] = ()
    camera_paths: tuple[str, ...] = ()
    lidar_path: str | None = None
    feature_key: str | None = None
    agent_history_times: np.ndarray | None = None  # [P] seconds before now, increasing, all < 0
    agent_history_poses: np.ndarray | None = None  # [A, P, 3] the agents' past keyframes
    agent_history_velocities: np.ndarray | None = None  # [A, P, 2]
    agent_history_valid: np.ndarray | None = None  # [A, P] bool

    @property
    def ego(self) -> np.ndarray:
        """The current ego state [7]."""
        return self.ego_states[-1]

    @property
    def num_agents(self) -> int:
        return len(self.agent_ids)

    @property
    def history_frames(self) -> int:
        """P, the agent keyframes before now (0 where the scene has no agent history)."""
        return 0 if self.agent_history_times is None else len(self.agent_history_times)

    def validate(self) -> Scene:
        """Raise `SceneError` naming the first bad field; return self when all is well."""
        _check(isinstance(self.token, str) and self.token != "", "token", "must be a non-empty string")
        _check(self.source in SOURCES, "source", f"must be one of {SOURCES}, got {self.source!r}")
        h = _shape(self.ego_times, "ego_times", 1)
        _check(h >= 1, "ego_times", "needs at least the current frame")
        _shape(self.ego_states, "ego_states", 2, (h, 7))
        _finite(self.ego_times, "ego_times")
        _finite(self.ego_states, "ego_states")
        _check(np.all(np.diff(self.ego_times) > 0), "ego_times", "must be strictly increasing")
        _check(abs(self.ego_times[-1]) < 1e-9, "ego_times", "must end at the current frame, t = 0")
        a = len(self.agent_ids)
        _check(len(set(self.agent_ids)) == a, "agent_ids", "must be unique")
        t = _shape(self.agent_times, "agent_times", 1)
        _finite(self.agent_times, "agent_times")
        _check(t == 0 or np.all(np.diff(self.agent_times) > 0), "agent_times", "must be strictly increasing")
        _shape(self.agent_categories, "agent_categories", 1, (a,))
        _check(
            a == 0 or (self.agent_categories.min() >= 0 and self.agent_categories.max() < len(CATEGORIES)),
            "agent_categories",
            f"holds an unknown category (known: {CATEGORIES})",
        )
        _shape(self.agent_sizes, "agent_sizes", 2, (a, 3))
        _finite(self.agent_sizes, "agent_sizes")
        _check(np.all(self.agent_sizes[:, :2] > 0), "agent_sizes", "length and width must be positive")
        _shape(self.agent_poses, "agent_poses", 3, (a, t, 3))
        _shape(self.agent_velocities, "agent_velocities", 3, (a, t, 2))
        _shape(self.agent_valid, "agent_valid", 2, (a, t))
        _check(self.agent_valid.dtype == bool, "agent_valid", "must be boolean")
        _finite(self.agent_poses[self.agent_valid], "agent_poses")
        _finite(self.agent_velocities[self.agent_valid], "agent_velocities")
        _check(a == 0 or np.all(self.agent_valid.any(axis=1)), "agent_valid", "every agent needs a valid keyframe")
        history = (
            self.agent_history_times,
            self.agent_history_poses,
            self.agent_history_velocities,
            self.agent_history_valid,
        )
        _check(
            all(h is None for h in history) or all(h is not None for h in history),
            "agent_history_times",
            "the four agent_history fields come together or not at all",
        )
        if self.agent_history_times is not None:
            p = _shape(self.agent_history_times, "agent_history_times", 1)
            _finite(self.agent_history_times, "agent_history_times")
            _check(p == 0 or np.all(np.diff(self.agent_history_times) > 0), "agent_history_times", "must increase")
            _check(p == 0 or self.agent_history_times[-1] < 0, "agent_history_times", "must lie before now (< 0)")
            _shape(self.agent_history_poses, "agent_history_poses", 3, (a, p, 3))
            _shape(self.agent_history_velocities, "agent_history_velocities", 3, (a, p, 2))
            _shape(self.agent_history_valid, "agent_history_valid", 2, (a, p))
            _check(self.agent_history_valid.dtype == bool, "agent_history_valid", "must be boolean")
            _finite(self.agent_history_poses[self.agent_history_valid], "agent_history_poses")
            _finite(self.agent_history_velocities[self.agent_history_valid], "agent_history_velocities")
        if self.agent_occluded is not None:
            _shape(self.agent_occluded, "agent_occluded", 1, (a,))
        n_lights = len(self.traffic_light_ids)
        if n_lights:
            _shape(self.traffic_light_red, "traffic_light_red", 2, (n_lights, t))
        if self.human_future is not None:
            _shape(self.human_future, "human_future", 2)
            _check(self.human_future.shape[1] == 3, "human_future", "must be [F, 3]")
            _finite(self.human_future, "human_future")
        if self.previous_ego is not None:
            _shape(self.previous_ego, "previous_ego", 1, (7,))
            _finite(self.previous_ego, "previous_ego")
        _check(0 <= self.driving_command < len(COMMANDS), "driving_command", f"must index {COMMANDS}")
        blocks = self.map.roadblock_by_id()
        for block_id in self.route_roadblock_ids:
            _check(block_id in blocks, "route_roadblock_ids", f"names unknown roadblock {block_id!r}")
        for lane in self.map.lanes:
            _check(lane.polygon.ndim == 2 and lane.polygon.shape[1] == 2, "map.lanes", f"lane {lane.id} polygon")
            _check(len(lane.centerline) >= 2, "map.lanes", f"lane {lane.id} centerline needs 2 points")
            _finite(lane.polygon, f"map.lanes[{lane.id}].polygon")
            _finite(lane.centerline, f"map.lanes[{lane.id}].centerline")
        return self


def history_slots(scene: Scene, times: tuple[float, ...]) -> list[tuple[int, int]]:
    """(slot in `times`, index in the scene's agent history) for each of `times` the scene has."""
    have = () if scene.agent_history_times is None else scene.agent_history_times
    slots = []
    for slot, t in enumerate(times):
        if len(have) and np.min(np.abs(have - t)) < 1e-6:
            slots.append((slot, int(np.argmin(np.abs(have - t)))))
    return slots


def scene_digest(scene: Scene) -> str:
    """SHA-256 of everything a scene holds (arrays by dtype, shape and bytes): equal digests, equal
    scenes; an edited speed limit or token changes it."""
    hasher = hashlib.sha256()
    _feed(hasher, scene)
    return hasher.hexdigest()


def _feed(hasher, value) -> None:
    if isinstance(value, np.ndarray):
        feed_array(hasher, value)
    elif dataclasses.is_dataclass(value):
        hasher.update(type(value).__name__.encode())
        for f in dataclasses.fields(value):
            hasher.update(f.name.encode())
            _feed(hasher, getattr(value, f.name))
    elif isinstance(value, (tuple, list)):
        hasher.update(f"seq{len(value)}".encode())
        for item in value:
            _feed(hasher, item)
    else:
        hasher.update(f"{type(value).__name__}:{value!r};".encode())


def _check(ok: bool, name: str, message: str) -> None:
    if not ok:
        raise SceneError(f"Scene.{name}: {message}")


def _shape(array: np.ndarray, name: str, ndim: int, shape: tuple | None = None) -> int:
    _check(isinstance(array, np.ndarray), name, f"must be a numpy array, got {type(array).__name__}")
    _check(array.ndim == ndim, name, f"must have {ndim} dimensions, got shape {array.shape}")
    if shape is not None:
        _check(array.shape == shape, name, f"must have shape {shape}, got {array.shape}")
    return array.shape[0]


def _finite(array: np.ndarray, name: str) -> None:
    _check(bool(np.all(np.isfinite(array))), name, "holds NaN or inf")
