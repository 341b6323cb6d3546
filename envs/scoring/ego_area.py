"""Ego-area flags per (plan, step) (`PDMScorer._calculate_ego_area`): in multiple lanes, off the
drivable area, in oncoming traffic (centre in no on-route lane), centre / rear axle in an intersection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from navplan.envs.scoring.drivable_map import (
    DRIVABLE_LAYERS,
    INTERSECTION,
    LANE_LAYERS,
    DrivableMap,
)


@dataclass(frozen=True)
class EgoArea:
    multiple_lanes: np.ndarray  # [K, S]
    non_drivable: np.ndarray  # [K, S]
    oncoming: np.ndarray  # [K, S]
    center_in_intersection: np.ndarray  # [K, S]
    rear_axle_in_intersection: np.ndarray  # [K, S]


def ego_area(coords: np.ndarray, rear_axle: np.ndarray, drivable: DrivableMap, route_lane_ids: set[str]) -> EgoArea:
    """coords [K, S, 5, 2] (FL, RL, RR, FR, centre); rear_axle [K, S, 2]."""
    k, s = coords.shape[:2]
    points = np.concatenate([coords, rear_axle[:, :, None, :]], axis=2)  # [K, S, 6, 2]
    inside = drivable.points_in_polygons(points.reshape(-1, 2)).reshape(len(drivable.tokens), k, s, 6)
    lanes = drivable.indices(LANE_LAYERS)
    in_lanes = inside[lanes]
    corners_in_lanes = in_lanes[..., :4].sum(axis=-1)  # [L, K, S]
    multiple = ((corners_in_lanes > 0).sum(axis=0) > 1) & np.all(corners_in_lanes != 4, axis=0)
    in_drivable = inside[drivable.indices(DRIVABLE_LAYERS)][..., :4].any(axis=0)
    non_drivable = in_drivable.sum(axis=-1) < 4
    on_route = np.array([drivable.tokens[i] in route_lane_ids for i in lanes], dtype=bool)
    oncoming = in_lanes[on_route, :, :, 4].sum(axis=0) == 0 if on_route.any() else np.ones((k, s), bool)
    # STRtree query(point, predicate="within"): strictly inside some intersection polygon
    in_intersection = inside[drivable.indices((INTERSECTION,))].any(axis=0)
    return EgoArea(multiple, non_drivable, oncoming, in_intersection[..., 4], in_intersection[..., 5])


def footprint_polygons(coords: np.ndarray) -> np.ndarray:
    """Ego polygons [K, S] from coords [K, S, 5, 2] (ring FL, RL, RR, FR)."""
    return shapely.polygons(coords[..., :4, :])
