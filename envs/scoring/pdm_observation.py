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

from envs.constants import (
    AGENT_CATEGORIES,
    CATEGORIES,
    MAP_RADIUS,
    MAX_DYNAMIC_OBJECTS,
    MAX_STATIC_OBJECTS,
    PDM_OBSERVATION_RES,
    SIM_DT,
)
from envs.geometry import box_corners, ego_corners, wrap_angle
from envs.scene import Scene
from envs.scoring.observation import Observation


@dataclass(frozen=True)
class PlannerObservation:
    objects: Observation  # [A', S] boxes at 10 Hz (already without tracks the ego overlaps at t = 0)
    speeds: np.ndarray  # [A'] |v| of each track now
    headings: np.ndarray  # [A'] heading of each track now
    red_lights: list  # [(token, shapely polygon)]


def planner_observation(scene: Scene, ego: np.ndarray, red_lights: list, steps: int = 52) -> PlannerObservation:
    """The forecast for `steps` 10 Hz indices (PDM-Closed reads up to index 50)."""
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

    speed = np.hypot(velocities[rows, 0], velocities[rows, 1])
    heading = poses[rows, 2]
    velocity_angle = np.arctan2(velocities[rows, 1], velocities[rows, 0])
    forward = np.abs(wrap_angle(heading - velocity_angle)) < np.pi / 2
    track_heading = np.where(forward, heading, wrap_angle(heading + np.pi))
    dxy = np.stack([np.cos(track_heading) * speed, np.sin(track_heading) * speed], axis=-1)
    dxy[~is_agent[rows]] = 0.0

    c, s = np.cos(heading), np.sin(heading)
    base = box_corners(poses[rows, 0], poses[rows, 1], c, s, scene.agent_sizes[rows, 0] / 2, scene.agent_sizes[rows, 1] / 2)[:, :4]
    sample_time = (np.arange(steps) // PDM_OBSERVATION_RES) * PDM_OBSERVATION_RES * SIM_DT  # [S]
    corners = base[:, None] + dxy[:, None, None, :] * sample_time[None, :, None, None]
    centers = corners.mean(axis=2)
    valid = np.ones((len(rows), steps), bool)

    ego_box = shapely.Polygon(ego_corners(np.array(ego[0]), np.array(ego[1]), np.array(ego[2]))[:4])
    overlapping = shapely.intersects(shapely.polygons(base), ego_box) if len(rows) else np.zeros(0, bool)
    valid[overlapping] = False
    kept_lights = [(token, shape) for token, shape in red_lights if not (ego_box.intersects(shape) and ego_box.within(shape))]

    first_speed = speed
    stopped = ~is_agent[rows] | (first_speed <= 5e-2)
    objects = Observation(
        corners, centers, np.broadcast_to(heading[:, None], (len(rows), steps)).copy(),
        np.broadcast_to(dxy[:, None], (len(rows), steps, 2)).copy(), valid, is_agent[rows], stopped,
        tuple(scene.agent_ids[i] for i in rows),
    )
    return PlannerObservation(objects, speed, heading, kept_lights)

