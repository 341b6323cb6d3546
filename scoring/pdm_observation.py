"""PDM-Closed's own observation: a constant-velocity forecast of the current detections
(`PDMObservation.update`, `PDMObjectManager`), materialised at 10 Hz like the scoring observation.

The planner sees tracks within 100 m of the ego centre, the nearest 50 vehicles / 25 pedestrians /
10 bicycles / 50 static objects, each forecast along its heading (reversed when it drives
backwards) and held for two 0.1 s steps per forecast sample; red lights on the route are obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from navplan.data.constants import (
    AGENT_CATEGORIES,
    CATEGORIES,
    MAP_RADIUS,
    MAX_DYNAMIC_OBJECTS,
    MAX_STATIC_OBJECTS,
    PDM_OBSERVATION_RES,
    SIM_DT,
)
from navplan.data.geometry import box_corners, ego_corners, wrap_angle
from navplan.data.scene import Scene
from navplan.scoring.observation import Observation


@dataclass(frozen=True)
class PlannerObservation:
    objects: Observation  # [A', S] boxes at 10 Hz (already without tracks the ego overlaps at t = 0)
    speeds: np.ndarray  # [A'] |v| of each track now
    headings: np.ndarray  # [A'] heading of each track now
    red_lights: list  # [(token, shapely polygon)]


FORECASTS = ("constant_velocity", "constant_acceleration")
"""How PDM-Closed forecasts what it sees now: NAVSIM's constant velocity, or (a control of this benchmark)
each agent's acceleration from its last history keyframe held until it stops."""


def planner_observation(
    scene: Scene, ego: np.ndarray, red_lights: list, steps: int = 52, forecast: str = "constant_velocity"
) -> PlannerObservation:
    """The forecast for `steps` 10 Hz indices (PDM-Closed reads up to index 50)."""
    if forecast not in FORECASTS:
        raise ValueError(f"forecast must be one of {FORECASTS}, got {forecast!r}")
    now = scene.agent_valid[:, 0]
    poses, velocities = scene.agent_poses[:, 0], scene.agent_velocities[:, 0]
    ego_center = ego_corners(np.array(ego[0]), np.array(ego[1]), np.array(ego[2]))[4]
    dist = np.hypot(poses[:, 0] - ego_center[0], poses[:, 1] - ego_center[1])
    candidates = np.flatnonzero(now & (dist <= MAP_RADIUS))
    is_agent = np.isin(scene.agent_categories, list(AGENT_CATEGORIES))
    chosen: list[int] = []
    for name, cap in MAX_DYNAMIC_OBJECTS.items():
        rows = candidates[scene.agent_categories[candidates] == CATEGORIES.index(name)]
        chosen.extend(rows[np.argsort(dist[rows], kind="stable")][:cap])
    static = candidates[~is_agent[candidates]]
    static_chosen = list(static[np.argsort(dist[static], kind="stable")][:MAX_STATIC_OBJECTS])
    rows = np.array(static_chosen + chosen, dtype=np.int64)
    accelerations = history_accelerations(scene)[rows] if forecast == "constant_acceleration" else None
    return constant_velocity_forecast(
        poses[rows],
        velocities[rows],
        scene.agent_sizes[rows, :2],
        is_agent[rows],
        tuple(scene.agent_ids[i] for i in rows),
        ego,
        red_lights,
        steps,
        accelerations,
    )


def history_accelerations(scene: Scene) -> np.ndarray:
    """[A] each agent's speed change per second from its last history keyframe to now (0 where the
    scene has no history or the agent was not seen then): what the frame tells of acceleration."""
    out = np.zeros(len(scene.agent_ids))
    if not scene.history_frames:
        return out
    dt = -float(scene.agent_history_times[-1])
    then = np.hypot(*scene.agent_history_velocities[:, -1].T)
    now = np.hypot(*scene.agent_velocities[:, 0].T)
    known = scene.agent_history_valid[:, -1] & scene.agent_valid[:, 0]
    out[known] = (now[known] - then[known]) / dt
    return out


def constant_velocity_forecast(
    poses: np.ndarray,
    velocities: np.ndarray,
    sizes: np.ndarray,
    is_agent: np.ndarray,
    track_ids: tuple[str, ...],
    ego: np.ndarray,
    red_lights: list,
    steps: int = 52,
    accelerations: np.ndarray | None = None,
) -> PlannerObservation:
    """`PDMObjectManager`'s forecast of boxes seen now (global poses [A, 3], velocities [A, 2],
    length / width [A, 2]): agents move along their heading at their current speed, static objects
    stay; boxes the ego overlaps now and red lights it already stands in are dropped. With
    `accelerations` [A] agents change speed at that rate until they stop (never reversing)."""
    speed = np.hypot(velocities[:, 0], velocities[:, 1])
    heading = poses[:, 2]
    velocity_angle = np.arctan2(velocities[:, 1], velocities[:, 0])
    forward = np.abs(wrap_angle(heading - velocity_angle)) < np.pi / 2
    track_heading = np.where(forward, heading, wrap_angle(heading + np.pi))
    dxy = np.stack([np.cos(track_heading) * speed, np.sin(track_heading) * speed], axis=-1)
    dxy[~is_agent] = 0.0

    c, s = np.cos(heading), np.sin(heading)
    base = box_corners(poses[:, 0], poses[:, 1], c, s, sizes[:, 0] / 2, sizes[:, 1] / 2)[:, :4]
    sample_time = (np.arange(steps) // PDM_OBSERVATION_RES) * PDM_OBSERVATION_RES * SIM_DT  # [S]
    if accelerations is None:
        corners = base[:, None] + dxy[:, None, None, :] * sample_time[None, :, None, None]
    else:
        a = np.where(is_agent, accelerations, 0.0)
        stop = np.where(a < 0, speed / np.maximum(-a, 1e-9), np.inf)
        moving = np.minimum(sample_time[None], stop[:, None])  # [A, S]
        distance = speed[:, None] * moving + 0.5 * a[:, None] * moving**2
        unit = np.where(speed[:, None] > 0, dxy / np.maximum(speed, 1e-12)[:, None], 0.0)
        corners = base[:, None] + unit[:, None, None, :] * distance[:, :, None, None]
    centers = corners.mean(axis=2)
    valid = np.ones((len(poses), steps), bool)

    ego_box = shapely.Polygon(ego_corners(np.array(ego[0]), np.array(ego[1]), np.array(ego[2]))[:4])
    overlapping = shapely.intersects(shapely.polygons(base), ego_box) if len(poses) else np.zeros(0, bool)
    valid[overlapping] = False
    kept_lights = [
        (token, shape) for token, shape in red_lights if not (ego_box.intersects(shape) and ego_box.within(shape))
    ]

    stopped = ~is_agent | (speed <= 5e-2)
    objects = Observation(
        corners,
        centers,
        np.broadcast_to(heading[:, None], (len(poses), steps)).copy(),
        np.broadcast_to(dxy[:, None], (len(poses), steps, 2)).copy(),
        valid,
        is_agent,
        stopped,
        tuple(track_ids),
    )
    return PlannerObservation(objects, speed, heading, kept_lights)
