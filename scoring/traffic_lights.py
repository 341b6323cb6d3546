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


def traffic_light_compliance(coords: np.ndarray, lights: list[tuple[shapely.Polygon, np.ndarray]]) -> np.ndarray:
    """coords [K, S, 5, 2] ego boxes (FL, RL, RR, FR, centre) -> TLC [K] in {0, 1}.

    Only the boxes of red steps whose bounding box meets the light's are made into polygons and
    tested: the others cannot touch it."""
    k, s = coords.shape[:2]
    out = np.ones(k)
    if not lights:
        return out
    corners = coords[..., :4, :]
    low, high = corners.min(axis=2), corners.max(axis=2)  # [K, S, 2]
    for shape, red in lights:
        xmin, ymin, xmax, ymax = shapely.bounds(shape)
        near = (
            red[None, :s]
            & (low[..., 0] <= xmax)
            & (high[..., 0] >= xmin)
            & (low[..., 1] <= ymax)
            & (high[..., 1] >= ymin)
        )
        plans, steps = np.nonzero(near)
        if len(plans):
            hits = shapely.intersects(shapely.polygons(corners[plans, steps]), shape)
            out[plans[hits]] = 0.0
    return out
