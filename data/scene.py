"""`Scene`: what one recorded (or generated) driving frame holds, as frozen arrays.

A scene is the one object every package shares. It keeps the log's own 2 Hz keyframes; the
10 Hz interpolation NAVSIM's scorer needs lives in the scoring cache (`scoring.cache`).
Coordinates are global map metres; the ego reference point is the rear axle; ego velocity and
acceleration are in the ego body frame; agent boxes are given at their centre with global-frame
velocity (NAVSIM's conventions: `navsim/common/dataclasses.py` upstream).
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field

import numpy as np

from navplan.core.fingerprint import feed_array
from navplan.data.constants import CATEGORIES, EC_MAX_FRAME_GAP_S

EGO_FIELDS = ("x", "y", "heading", "vx", "vy", "ax", "ay")
COMMANDS = ("left", "straight", "right", "unknown")
SOURCES = ("navsim", "synthetic", "av2", "highway", "json", "metric_cache")
ROADBLOCK, LANE, LANE_CONNECTOR, INTERSECTION, CARPARK_AREA = range(5)
"""The map layers of NAVSIM's drivable-area map (`PDMDrivableMap`), as codes."""
FRAME_TYPES = ("original", "synthetic")
"""NAVSIM v2's `SceneFrameType`: the human filter applies to original (logged) frames only."""
PREVIOUS_FRAME_US, MAX_FRAME_GAP_US = 500_000, round(EC_MAX_FRAME_GAP_S * 1e6)  # the frame EC pairs with

# Plausible ranges: a value outside them is a broken file, not a scene (UTM coordinates are ~4e6 m, an
# articulated bus ~18 m long, a highway ~40 m/s); every reader's scenes and the JSON schema use these.
MAX_COORDINATE_M = 1e7
MAX_HEADING_RAD = 4 * np.pi
MAX_SPEED_MPS = 100.0
MAX_ACCELERATION_MPS2 = 50.0
MAX_AGENT_LENGTH_M, MAX_AGENT_WIDTH_M, MAX_AGENT_HEIGHT_M = 50.0, 10.0, 10.0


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


def drivable_areas(map_data: MapData) -> tuple[Area, ...]:
    """The areas drawn as road besides the roadblocks: carparks, and the intersections of a map that
    has no roadblock connectors to cover them (a metric cache's, whose drivable map holds intersections)."""
    if any(block.connector for block in map_data.roadblocks) or not map_data.intersections:
        return map_data.carpark_areas
    return map_data.carpark_areas + map_data.intersections


@dataclass(frozen=True)
class Rings:
    """Simple polygons as their exterior rings, concatenated: ring p is `vertices[offsets[p]:offsets[p + 1]]`."""

    vertices: np.ndarray  # [V, 2]
    offsets: np.ndarray  # [P + 1] int64

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def ring(self, index: int) -> np.ndarray:
        return self.vertices[self.offsets[index] : self.offsets[index + 1]]

    @classmethod
    def of(cls, rings) -> Rings:
        rings = [np.asarray(r, dtype=np.float64).reshape(-1, 2) for r in rings]
        vertices = np.concatenate(rings) if rings else np.zeros((0, 2))
        return cls(vertices, np.cumsum([0] + [len(r) for r in rings]).astype(np.int64))


@dataclass(frozen=True)
class ScoringInputs:
    """What a NAVSIM metric cache holds for scoring, read by the scorer instead of derived from the map.

    A cache has no lane graph to rebuild the route and centreline from, and NAVSIM scores against the
    PDM-Closed trajectory it cached without planning it again; so a scene read from a cache keeps these
    inputs exactly as the cache gives them, for the one NAVSIM version that wrote it. Agent boxes are
    the cache's own polygons at the scene's 10 Hz agent steps (`Scene.agent_times`). States are NAVSIM
    state arrays [11] (`scoring.simulation.state_index.StateIndex`).
    """

    version: str  # "v1" (navsim v1.x cache) or "v2" (v2.x): the only version these inputs score
    initial_state: np.ndarray  # [11] the ego now, steering and yaw rates included
    pdm_closed_times_us: np.ndarray  # [N] int64
    pdm_closed_poses: np.ndarray  # [N, 3] global rear-axle poses
    centerline: np.ndarray  # [M, 3] x, y, heading (`PDMPath`)
    route_lane_ids: tuple[str, ...]
    drivable_ids: tuple[str, ...]
    drivable_layers: np.ndarray  # [P] int64 layer codes (ROADBLOCK ... CARPARK_AREA above)
    drivable_polygons: Rings
    agent_corners: np.ndarray  # [A, S, 4, 2] front-left, rear-left, rear-right, front-right
    agent_centroids: np.ndarray  # [A, S, 2]
    history_times_us: np.ndarray  # [H] int64: v2's past ego trajectory (empty for v1)
    history_states: np.ndarray  # [H, 11]
    red_light_ids: tuple[str, ...] = ()  # v2: the lane connectors whose red light is on route
    red_light_polygons: Rings = field(default_factory=lambda: Rings.of([]))
    red_light_on: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))  # [L, S]
    agent_now: np.ndarray | None = None
    """[A] bool: in the log's current frame (v2's `current_tracked_objects`, what reactive traffic starts
    from). A track seen in one keyframe only fills every interpolated step, t = 0 included, yet is not
    in it. None: the agents valid at step 0."""

    def previous_frame(self, now_us: int) -> tuple[np.ndarray, int] | None:
        """(state [11], time in us) of the logged frame before `now_us` that NAVSIM pairs with it for EC:
        the past state nearest 0.5 s earlier, if it lies 0 ... 0.55 s before now (logged frames are
        about, not exactly, 0.5 s apart); None without one."""
        earlier = np.flatnonzero(self.history_times_us < now_us)
        if not len(earlier):
            return None
        best = earlier[np.argmin(np.abs(self.history_times_us[earlier] - (now_us - PREVIOUS_FRAME_US)))]
        gap = now_us - int(self.history_times_us[best])
        if not 0 < gap < MAX_FRAME_GAP_US or round(gap / 100_000) == 0:
            return None
        return self.history_states[best].copy(), int(self.history_times_us[best])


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
    frame_type: str = "original"  # one of FRAME_TYPES
    scoring_inputs: ScoringInputs | None = None  # what a metric cache precomputed (see `ScoringInputs`)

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

    def _check_ranges(self) -> None:
        """Values a recording can hold: refused outside the plausible ranges rather than scored."""
        ego, agents = self.ego_states, self.agent_poses[self.agent_valid]
        _range(ego[:, :2], MAX_COORDINATE_M, "ego_states", "position (m)")
        _range(ego[:, 2], MAX_HEADING_RAD, "ego_states", "heading (rad)")
        _range(ego[:, 3:5], MAX_SPEED_MPS, "ego_states", "velocity (m/s)")
        _range(ego[:, 5:7], MAX_ACCELERATION_MPS2, "ego_states", "acceleration (m/s^2)")
        _range(agents[:, :2], MAX_COORDINATE_M, "agent_poses", "position (m)")
        _range(agents[:, 2], MAX_HEADING_RAD, "agent_poses", "heading (rad)")
        _range(self.agent_velocities[self.agent_valid], MAX_SPEED_MPS, "agent_velocities", "velocity (m/s)")
        for column, bound, what in (
            (0, MAX_AGENT_LENGTH_M, "length (m)"),
            (1, MAX_AGENT_WIDTH_M, "width (m)"),
            (2, MAX_AGENT_HEIGHT_M, "height (m)"),
        ):
            _range(self.agent_sizes[:, column], bound, "agent_sizes", what)
        if self.human_future is not None:
            _range(self.human_future[:, :2], MAX_COORDINATE_M, "human_future", "position (m)")
        _check(self.timestamp_us >= 0, "timestamp_us", f"must be >= 0, got {self.timestamp_us}")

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
        # a metric cache holds lane polygons but no lane centrelines: those lanes carry none ([0, 2])
        no_centerlines = self.scoring_inputs is not None
        for lane in self.map.lanes:
            _check(lane.polygon.ndim == 2 and lane.polygon.shape[1] == 2, "map.lanes", f"lane {lane.id} polygon")
            _check(
                len(lane.centerline) >= 2 or (no_centerlines and lane.centerline.shape == (0, 2)),
                "map.lanes",
                f"lane {lane.id} centerline needs 2 points",
            )
            _finite(lane.polygon, f"map.lanes[{lane.id}].polygon")
            _finite(lane.centerline, f"map.lanes[{lane.id}].centerline")
        _check(self.frame_type in FRAME_TYPES, "frame_type", f"must be one of {FRAME_TYPES}, got {self.frame_type!r}")
        self._check_ranges()
        _check_map(self.map)
        if self.scoring_inputs is not None:
            _check_inputs(self.scoring_inputs, self.agent_valid)
        return self


def _check_map(data: MapData) -> None:
    """The map's geometry and links: ids unique, rings of positive area, centrelines without repeated
    consecutive points, every link naming an object of the map (a metric cache's lanes do not name
    their roadblock: an empty roadblock id is not a link). Traffic lights may name connectors beyond
    a cropped map (NAVSIM's logs list every light of the intersection): they are not links here."""
    lanes, blocks = data.lane_by_id(), data.roadblock_by_id()
    _check(len(lanes) == len(data.lanes), "map.lanes", f"lane ids must be unique, {_repeated(data.lanes)!r} repeats")
    _check(
        len(blocks) == len(data.roadblocks),
        "map.roadblocks",
        f"roadblock ids must be unique, {_repeated(data.roadblocks)!r} repeats",
    )
    rings = [
        (kind, item)
        for kind, items in (
            ("lanes", data.lanes),
            ("roadblocks", data.roadblocks),
            ("intersections", data.intersections),
            ("carpark_areas", data.carpark_areas),
        )
        for item in items
        if len(item.polygon) or kind != "lanes"  # a metric cache's lane holds no polygon of its own
    ]
    for kind, item in rings:
        if len(item.polygon) < 3:
            _check(False, f"map.{kind}[{item.id}].polygon", f"needs 3 points, got {len(item.polygon)}")
    areas = _ring_areas([item.polygon for _, item in rings])
    for i in np.flatnonzero(~(areas > 1e-6))[:1]:
        kind, item = rings[i]
        _check(False, f"map.{kind}[{item.id}].polygon", f"has no area ({areas[i]:.3g} m^2)")
    lines = [lane for lane in data.lanes if len(lane.centerline) >= 2]
    if lines:  # one pass over every centreline: a zero step anywhere but across two lines is a repeat
        points = np.concatenate([lane.centerline for lane in lines])
        zero = np.flatnonzero(np.all(np.diff(points, axis=0) == 0, axis=1))
        ends = np.cumsum([len(lane.centerline) for lane in lines])
        for step in zero:
            owner = int(np.searchsorted(ends, step, side="right"))
            if step + 1 < ends[owner]:  # both points on the same lane
                _check(
                    False,
                    f"map.lanes[{lines[owner].id}].centerline",
                    "repeats a point (consecutive points must differ)",
                )
    for lane in data.lanes:  # messages are built only for what fails: this runs for every scene read
        for link in (*lane.incoming, *lane.outgoing):
            if link not in lanes:
                _check(False, f"map.lanes[{lane.id}]", f"links lane {link!r}, which the map does not hold")
        if blocks and lane.roadblock_id and lane.roadblock_id not in blocks:  # "": a reader that does not know it
            _check(False, f"map.lanes[{lane.id}]", f"names unknown roadblock {lane.roadblock_id!r}")
    for block in data.roadblocks:
        for lane_id in block.lanes:
            if lane_id not in lanes:
                _check(False, f"map.roadblocks[{block.id}]", f"holds lane {lane_id!r}, which the map does not hold")
        for link in (*block.incoming, *block.outgoing):
            if link not in blocks:
                _check(False, f"map.roadblocks[{block.id}]", f"links roadblock {link!r}, which the map does not hold")


def _ring_areas(rings: list[np.ndarray]) -> np.ndarray:
    """Shoelace areas of many rings [N_i, 2] at once (each taken relative to its first point)."""
    if not rings:
        return np.zeros(0)
    sizes = np.array([len(r) for r in rings])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    points = np.concatenate(rings) - np.repeat(np.stack([r[0] for r in rings]), sizes, axis=0)
    following = np.arange(len(points)) + 1
    following[starts + sizes - 1] = starts  # each ring closes on its first point
    cross = points[:, 0] * points[following, 1] - points[:, 1] * points[following, 0]
    return 0.5 * np.abs(np.add.reduceat(cross, starts))


def without_repeated_points(line: np.ndarray) -> np.ndarray:
    """A polyline [N, 2] without consecutive repeats: the same line, as `Scene.validate` takes it (map
    files repeat a vertex now and then; a reader drops the repeat rather than the scene)."""
    if len(line) < 2:
        return line
    keep = np.concatenate([[True], np.any(np.diff(line, axis=0) != 0, axis=1)])
    return line if keep.all() else line[keep]


def _repeated(items) -> str:
    seen = set()
    for item in items:
        if item.id in seen:
            return item.id
        seen.add(item.id)
    return ""


def _check_inputs(inputs: ScoringInputs, valid: np.ndarray) -> None:
    """Shapes and finiteness of a metric cache's scoring inputs (`valid` [A, S]: the scene's agents)."""
    agents, steps = valid.shape
    name = "scoring_inputs"
    _check(inputs.version in ("v1", "v2"), f"{name}.version", f"must be 'v1' or 'v2', got {inputs.version!r}")
    _shape(inputs.initial_state, f"{name}.initial_state", 1, (11,))
    n = _shape(inputs.pdm_closed_poses, f"{name}.pdm_closed_poses", 2)
    _check(n >= 2 and inputs.pdm_closed_poses.shape[1] == 3, f"{name}.pdm_closed_poses", "must be [N >= 2, 3]")
    _shape(inputs.pdm_closed_times_us, f"{name}.pdm_closed_times_us", 1, (n,))
    _check(np.all(np.diff(inputs.pdm_closed_times_us) > 0), f"{name}.pdm_closed_times_us", "must increase")
    m = _shape(inputs.centerline, f"{name}.centerline", 2)
    _check(m >= 2 and inputs.centerline.shape[1] == 3, f"{name}.centerline", "must be [M >= 2, 3]")
    p = _shape(inputs.drivable_layers, f"{name}.drivable_layers", 1, (len(inputs.drivable_ids),))
    _check(len(inputs.drivable_polygons) == p, f"{name}.drivable_polygons", f"must hold {p} rings")
    _shape(inputs.agent_corners, f"{name}.agent_corners", 4, (agents, steps, 4, 2))
    _shape(inputs.agent_centroids, f"{name}.agent_centroids", 3, (agents, steps, 2))
    h = _shape(inputs.history_times_us, f"{name}.history_times_us", 1)
    _shape(inputs.history_states, f"{name}.history_states", 2, (h, 11))
    lights = len(inputs.red_light_ids)
    _check(len(inputs.red_light_polygons) == lights, f"{name}.red_light_polygons", f"must hold {lights} rings")
    if lights:
        _shape(inputs.red_light_on, f"{name}.red_light_on", 2, (lights, steps))
    if inputs.agent_now is not None:
        _shape(inputs.agent_now, f"{name}.agent_now", 1, (agents,))
    for field_name in ("initial_state", "pdm_closed_poses", "centerline", "history_states"):
        _finite(getattr(inputs, field_name), f"{name}.{field_name}")
    _finite(inputs.drivable_polygons.vertices, f"{name}.drivable_polygons")
    _finite(inputs.agent_corners[valid], f"{name}.agent_corners")
    _finite(inputs.agent_centroids[valid], f"{name}.agent_centroids")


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


def _range(values: np.ndarray, bound: float, name: str, what: str) -> None:
    if values.size and not np.all(np.abs(values) <= bound):
        worst = float(values.flat[np.argmax(np.abs(values))])
        raise SceneError(f"Scene.{name}: {what} {worst:g} lies outside the plausible range +-{bound:g}")


def _finite(array: np.ndarray, name: str) -> None:
    _check(bool(np.all(np.isfinite(array))), name, "holds NaN or inf")
