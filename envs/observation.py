"""What a policy sees of a scene: a gymnasium `Dict` of finite boxes, all in the ego frame.

Frame: origin at the ego rear axle now, x forward, y left, metres, radians, m/s, m/s^2. Agents
hidden from the ego (the scene's line-of-sight occlusion) are left out, as a perception stack
would miss them. Padded entries are zero and flagged 0 in their mask.

| key              | shape      | content                                                                  |
|------------------|------------|--------------------------------------------------------------------------|
| `ego_status`     | [8]        | driving command one-hot (left, straight, right, unknown), vx, vy, ax, ay  |
| `ego_history`    | [4, 5]     | x, y, heading, vx, vy of the last 4 frames (0.5 s apart, oldest first)   |
| `agents`         | [N, 15]    | x, y, cos h, sin h, vx, vy, length, width, category one-hot (7)          |
| `agents_mask`    | [N]        | 1 for a real agent                                                       |
| `agents_history` | [N, 4, 4]  | the same agents' x, y, cos h, sin h at -2.0, -1.5, -1.0, -0.5 s          |
| `agents_history_mask` | [N, 4] | 1 where the scene has that agent at that past keyframe                  |
| `map_polylines`  | [M, P, 2]  | lane / connector centrelines in driving direction, P points each         |
| `map_attributes` | [M, 4]     | on route, is connector, speed limit (m/s, 0 unknown), red light now      |
| `map_mask`       | [M]        | 1 for a real polyline                                                    |
| `route`          | [R, 3]     | x, y, heading of the route centreline ahead, `route_spacing_m` apart     |
| `bev`            | [C, S, S]  | optional raster in [0, 1] (`envs.bev_raster.CHANNELS`)                   |
| `features`       | [L, d]     | optional precomputed features of the scene (`core.feature_cache`)        |
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from navplan.core.feature_cache import open_features
from navplan.data.constants import AGENT_HISTORY_TIMES, CATEGORIES, OBSERVED_AGENT_RADIUS_M, OBSERVED_AGENTS
from navplan.data.geometry import absolute_to_relative
from navplan.data.scene import Scene, history_slots
from navplan.envs.bev_raster import CHANNELS, rasterize
from navplan.scoring.cache import ScoringCache
from navplan.scoring.simulation.state_index import StateIndex

OBSERVATION_KEYS = (
    "ego_status",
    "ego_history",
    "agents",
    "agents_mask",
    "agents_history",
    "agents_history_mask",
    "map_polylines",
    "map_attributes",
    "map_mask",
    "route",
    "bev",
    "features",
)
HISTORY_FRAMES = 4
OBSERVATION_VERSION = 2
"""The observation layout: 2 added `agents_history` and the BEV's agent-history channels."""
AGENT_FEATURES = 8 + len(CATEGORIES)
MAP_ATTRIBUTES = 4
POSITION_BOUND = 1000.0  # m; observations are clipped into their boxes
SPEED_BOUND = 100.0  # m/s and m/s^2
FEATURE_BOUND = 1e4  # cached features are clipped into +-1e4


@dataclass(frozen=True)
class ObservationConfig:
    """Sizes of the padded observation arrays."""

    max_agents: int = OBSERVED_AGENTS
    """N: the nearest visible agents at t = 0 within `agent_radius_m`."""
    agent_radius_m: float = OBSERVED_AGENT_RADIUS_M
    max_polylines: int = 48
    """M: the nearest lane / connector centrelines within `map_radius_m`."""
    polyline_points: int = 20
    """P: points per polyline, evenly spaced along its length."""
    map_radius_m: float = 80.0
    route_points: int = 20
    """R: route centreline samples ahead of the ego."""
    route_spacing_m: float = 5.0
    bev: bool = False
    """Add the `bev` raster (needed by the image backbones)."""
    bev_pixels: int = 64
    bev_meters_per_pixel: float = 1.0
    features_path: str | None = None
    """Add `features`: per-scene-token tokens [L, d] from an .npz / .safetensors file."""

    def __post_init__(self):
        for name in ("max_agents", "max_polylines", "polyline_points", "route_points", "bev_pixels"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"observation.{name} must be a positive integer, got {value!r}")
        for name in ("agent_radius_m", "map_radius_m", "route_spacing_m", "bev_meters_per_pixel"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.integer, np.floating))
                or not value > 0
                or not np.isfinite(value)
            ):
                raise ValueError(f"observation.{name} must be a positive number, got {value!r}")
        if not isinstance(self.bev, bool):
            raise ValueError(f"observation.bev must be True or False, got {self.bev!r}")
        if self.features_path is not None and not isinstance(self.features_path, str):
            raise ValueError(f"observation.features_path must be a path string or None, got {self.features_path!r}")


def observation_space(config: ObservationConfig) -> spaces.Dict:
    def box(shape, low, high):
        return spaces.Box(np.float32(low), np.float32(high), shape, np.float32)

    n, m, p, r = config.max_agents, config.max_polylines, config.polyline_points, config.route_points
    items = {
        "ego_status": box((8,), -SPEED_BOUND, SPEED_BOUND),
        "ego_history": box((HISTORY_FRAMES, 5), -POSITION_BOUND, POSITION_BOUND),
        "agents": box((n, AGENT_FEATURES), -POSITION_BOUND, POSITION_BOUND),
        "agents_mask": box((n,), 0.0, 1.0),
        "agents_history": box((n, len(AGENT_HISTORY_TIMES), 4), -POSITION_BOUND, POSITION_BOUND),
        "agents_history_mask": box((n, len(AGENT_HISTORY_TIMES)), 0.0, 1.0),
        "map_polylines": box((m, p, 2), -POSITION_BOUND, POSITION_BOUND),
        "map_attributes": box((m, MAP_ATTRIBUTES), 0.0, SPEED_BOUND),
        "map_mask": box((m,), 0.0, 1.0),
        "route": box((r, 3), -POSITION_BOUND, POSITION_BOUND),
    }
    if config.bev:
        items["bev"] = box((len(CHANNELS), config.bev_pixels, config.bev_pixels), 0.0, 1.0)
    if config.features_path is not None:
        items["features"] = box(open_features(str(config.features_path)).shape, -FEATURE_BOUND, FEATURE_BOUND)
    return spaces.Dict(items)


def build_observation(cache: ScoringCache, config: ObservationConfig) -> dict[str, np.ndarray]:
    """The observation of a scene; a pure function of the scene (cache it per scene)."""
    scene = cache.scene
    obs = {
        "ego_status": _ego_status(scene),
        "ego_history": _ego_history(scene),
        **_agents(scene, config),
        **_map(cache, config),
        "route": _route(cache, config),
    }
    if config.bev:
        obs["bev"] = rasterize(cache, config.bev_pixels, config.bev_meters_per_pixel)
    if config.features_path is not None:
        obs["features"] = open_features(str(config.features_path))[scene.token]
    space = observation_space(config)
    return {key: np.clip(value, space[key].low, space[key].high).astype(np.float32) for key, value in obs.items()}


def _ego_status(scene: Scene) -> np.ndarray:
    command = np.zeros(4)
    command[int(scene.driving_command)] = 1.0
    return np.concatenate([command, scene.ego[3:7]])


def _ego_history(scene: Scene) -> np.ndarray:
    states = scene.ego_states[-HISTORY_FRAMES:]
    if len(states) < HISTORY_FRAMES:
        states = np.concatenate([np.repeat(states[:1], HISTORY_FRAMES - len(states), axis=0), states])
    ego = scene.ego
    out = np.zeros((HISTORY_FRAMES, 5))
    out[:, :3] = absolute_to_relative(ego[:3], states[:, :3])
    # body-frame velocities of past frames, rotated into the current ego frame
    dh = states[:, StateIndex.HEADING] - ego[StateIndex.HEADING]
    c, s = np.cos(dh), np.sin(dh)
    vx, vy = states[:, StateIndex.VELOCITY_X], states[:, StateIndex.VELOCITY_Y]
    out[:, 3] = c * vx - s * vy
    out[:, 4] = s * vx + c * vy
    return out


def observed_agents(scene: Scene, config: ObservationConfig) -> np.ndarray:
    """Indices of the agents an observation shows, in its order: valid and visible now, within
    `agent_radius_m`, the nearest `max_agents`."""
    if not scene.num_agents:
        return np.zeros(0, int)
    visible = scene.agent_valid[:, 0].copy()
    if scene.agent_occluded is not None:
        visible &= ~scene.agent_occluded
    poses = absolute_to_relative(scene.ego[:3], scene.agent_poses[:, 0])
    distance = np.hypot(poses[:, 0], poses[:, 1])
    chosen = np.flatnonzero(visible & (distance <= config.agent_radius_m))
    return chosen[np.argsort(distance[chosen], kind="stable")][: config.max_agents]


def _agents(scene: Scene, config: ObservationConfig) -> dict[str, np.ndarray]:
    n = config.max_agents
    features = np.zeros((n, AGENT_FEATURES))
    mask = np.zeros(n)
    if scene.num_agents:
        ego = scene.ego
        poses = absolute_to_relative(ego[:3], scene.agent_poses[:, 0])
        chosen = observed_agents(scene, config)
        c, s = np.cos(ego[2]), np.sin(ego[2])
        velocity = scene.agent_velocities[chosen, 0]
        k = len(chosen)
        features[:k, 0:2] = poses[chosen, :2]
        features[:k, 2] = np.cos(poses[chosen, 2])
        features[:k, 3] = np.sin(poses[chosen, 2])
        features[:k, 4] = c * velocity[:, 0] + s * velocity[:, 1]
        features[:k, 5] = -s * velocity[:, 0] + c * velocity[:, 1]
        features[:k, 6:8] = scene.agent_sizes[chosen, :2]
        features[np.arange(k), 8 + scene.agent_categories[chosen]] = 1.0
        mask[:k] = 1.0
        history, history_mask = _agent_history(scene, chosen, n)
    else:
        history, history_mask = np.zeros((n, len(AGENT_HISTORY_TIMES), 4)), np.zeros((n, len(AGENT_HISTORY_TIMES)))
    return {"agents": features, "agents_mask": mask, "agents_history": history, "agents_history_mask": history_mask}


def _agent_history(scene: Scene, chosen: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    history = np.zeros((n, len(AGENT_HISTORY_TIMES), 4))
    mask = np.zeros((n, len(AGENT_HISTORY_TIMES)))
    for slot, index in history_slots(scene, AGENT_HISTORY_TIMES):
        poses = absolute_to_relative(scene.ego[:3], scene.agent_history_poses[chosen, index])
        valid = scene.agent_history_valid[chosen, index]
        k = len(chosen)
        history[:k, slot] = np.column_stack([poses[:, :2], np.cos(poses[:, 2]), np.sin(poses[:, 2])]) * valid[:, None]
        mask[:k, slot] = valid
    return history, mask


def _resample(points: np.ndarray, count: int) -> np.ndarray:
    """`count` points evenly spaced along a polyline [N, 2]."""
    if len(points) == 1:
        return np.repeat(points, count, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    target = np.linspace(0.0, arc[-1], count)
    return np.stack([np.interp(target, arc, points[:, 0]), np.interp(target, arc, points[:, 1])], axis=1)


def _map(cache: ScoringCache, config: ObservationConfig) -> dict[str, np.ndarray]:
    scene = cache.scene
    m, p = config.max_polylines, config.polyline_points
    polylines = np.zeros((m, p, 2))
    attributes = np.zeros((m, MAP_ATTRIBUTES))
    mask = np.zeros(m)
    lanes = [lane for lane in scene.map.lanes if len(lane.centerline)]  # a metric cache's lanes have none
    if lanes:
        ego = scene.ego
        local = [
            absolute_to_relative(ego[:3], np.column_stack([lane.centerline, np.zeros(len(lane.centerline))]))[:, :2]
            for lane in lanes
        ]
        nearest = np.array([np.min(np.hypot(points[:, 0], points[:, 1])) for points in local])
        chosen = np.flatnonzero(nearest <= config.map_radius_m)
        chosen = chosen[np.argsort(nearest[chosen], kind="stable")][:m]
        route = set(cache.route_lane_ids)
        red = {
            lid
            for lid, lights in zip(scene.traffic_light_ids, scene.traffic_light_red, strict=False)
            if lights.size and lights[0]
        }
        for row, index in enumerate(chosen):
            lane = lanes[index]
            polylines[row] = _resample(local[index], p)
            attributes[row] = (lane.id in route, lane.connector, lane.speed_limit_mps or 0.0, lane.id in red)
            mask[row] = 1.0
    return {"map_polylines": polylines, "map_attributes": attributes, "map_mask": mask}


def _route(cache: ScoringCache, config: ObservationConfig) -> np.ndarray:
    try:
        centerline = cache.centerline
    except ValueError:  # no on-route lane near the ego: the route is unknown, all zeros
        return np.zeros((config.route_points, 3))
    ego = cache.scene.ego
    start = float(centerline.project(ego[None, :2])[0])
    poses = centerline.interpolate(start + config.route_spacing_m * np.arange(config.route_points))
    return absolute_to_relative(ego[:3], poses)
