"""TLC, traffic light compliance (v2): the ego box must never touch the polygon of a red light on
an on-route lane connector. The 2 Hz light status holds for the five 0.1 s steps that follow."""

from __future__ import annotations

import numpy as np
import shapely


def red_light_polygons(scene, route_lane_ids: list[str], steps: int) -> list[tuple[shapely.Polygon, np.ndarray]]:
    """[(polygon, red [steps])] for the lights whose lane connector is on the route."""
    lanes = scene.map.lane_by_id()
    route = set(route_lane_ids)
    out = []
    keyframe = np.minimum(np.arange(steps) // 5, max(scene.traffic_light_red.shape[1] - 1, 0))
    for i, lane_id in enumerate(scene.traffic_light_ids):
        if lane_id in route and lane_id in lanes:
            red = scene.traffic_light_red[i, keyframe]
            if red.any():
                out.append((shapely.Polygon(lanes[lane_id].polygon), red))
    return out


def traffic_light_compliance(ego_polygons: np.ndarray, lights: list[tuple[shapely.Polygon, np.ndarray]]) -> np.ndarray:
    """ego_polygons [K, S] -> TLC [K] in {0, 1}."""
    out = np.ones(ego_polygons.shape[0])
    for shape, red in lights:
        hits = shapely.intersects(ego_polygons, shape) & red[None, : ego_polygons.shape[1]]
        out[hits.any(axis=1)] = 0.0
    return out
