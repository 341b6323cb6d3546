"""Ego-area flags per (plan, step) (`PDMScorer._calculate_ego_area`): in multiple lanes, off the
drivable area, in oncoming traffic (centre in no on-route lane), centre / rear axle in an intersection.

The point tests give one membership row per map polygon; one compiled pass folds them into the
five flags by each polygon's role (lane, on-route lane, drivable, intersection).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from navplan.data.geometry import BOX_CORNERS, BoxIndex
from navplan.scoring.drivable_map import (
    DRIVABLE_LAYERS,
    INTERSECTION,
    LANE_LAYERS,
    DrivableMap,
)

IS_LANE, IS_ON_ROUTE, IS_DRIVABLE, IS_INTERSECTION = 1, 2, 4, 8


@dataclass(frozen=True)
class EgoArea:
    multiple_lanes: np.ndarray  # [K, S]
    non_drivable: np.ndarray  # [K, S]
    oncoming: np.ndarray  # [K, S]
    center_in_intersection: np.ndarray  # [K, S]
    rear_axle_in_intersection: np.ndarray  # [K, S]


def polygon_roles(drivable: DrivableMap, route_lane_ids: frozenset) -> np.ndarray:
    """[P] bit flags of what each map polygon counts for, built once per (map, route)."""
    cache = drivable.__dict__.setdefault("_roles", {})
    if route_lane_ids not in cache:
        roles = np.zeros(len(drivable.tokens), dtype=np.int64)
        roles[drivable.indices(LANE_LAYERS)] |= IS_LANE
        on_route = [i for i in drivable.indices(LANE_LAYERS) if drivable.tokens[i] in route_lane_ids]
        roles[on_route] |= IS_ON_ROUTE
        roles[drivable.indices(DRIVABLE_LAYERS)] |= IS_DRIVABLE
        roles[drivable.indices((INTERSECTION,))] |= IS_INTERSECTION
        cache[route_lane_ids] = roles
    return cache[route_lane_ids]


PLANS_PER_PASS = 64  # the point tests' [polygons, points] table of 64 plans stays in cache; more would not


def ego_area(coords: np.ndarray, rear_axle: np.ndarray, drivable: DrivableMap, route_lane_ids: frozenset) -> EgoArea:
    """coords [K, S, 5, 2] (FL, RL, RR, FR, centre); rear_axle [K, S, 2].

    Each point is tested only against the polygons its flags read (as upstream's reductions use
    them): the corners against lanes and the drivable area, the centre against on-route lanes and
    intersections, the rear axle against intersections."""
    k, s = coords.shape[:2]
    roles = polygon_roles(drivable, frozenset(route_lane_ids))
    groups = (
        np.flatnonzero(roles & (IS_LANE | IS_DRIVABLE)),
        np.flatnonzero(roles & (IS_ON_ROUTE | IS_INTERSECTION)),
        np.flatnonzero(roles & IS_INTERSECTION),
    )
    any_on_route = bool(np.any(roles & IS_ON_ROUTE))
    passes = []
    for a in range(0, max(k, 1), PLANS_PER_PASS):
        part = slice(a, a + PLANS_PER_PASS)
        corners = drivable.points_in_polygons(coords[part, :, BOX_CORNERS].reshape(-1, 2), groups[0])
        centre = drivable.points_in_polygons(coords[part, :, BoxIndex.CENTER].reshape(-1, 2), groups[1])
        axle = drivable.points_in_polygons(rear_axle[part].reshape(-1, 2), groups[2])
        passes.append(
            _fold_flags(corners, roles[groups[0]], centre, roles[groups[1]], axle, centre.shape[1], any_on_route)
        )  # each pass: [5, plans * S]
    flags = (passes[0] if len(passes) == 1 else np.concatenate(passes, axis=1)).reshape(5, k, s)
    return EgoArea(*flags)


@numba.njit(cache=True)
def _fold_flags(corners, corner_roles, centre, centre_roles, axle, n_states, any_on_route):
    """Memberships -> [5, n_states]: multiple lanes, non-drivable, oncoming, centre and rear axle in an
    intersection (upstream's reductions, polygon by polygon). corners [Pc, n_states * 4], centre
    [Pm, n_states], axle [Pa, n_states]."""
    lanes_touched = np.zeros(n_states, np.int64)
    lane_holds_all = np.zeros(n_states, np.bool_)
    corner_drivable = np.zeros((n_states, 4), np.bool_)
    center_on_route = np.zeros(n_states, np.bool_)
    out = np.zeros((5, n_states), np.bool_)
    for p in range(corners.shape[0]):
        role, row = corner_roles[p], corners[p]
        for state in range(n_states):
            b = state * 4
            if role & IS_LANE:
                inside = np.int64(row[b]) + row[b + 1] + row[b + 2] + row[b + 3]
                if inside > 0:
                    lanes_touched[state] += 1
                if inside == 4:
                    lane_holds_all[state] = True
            if role & IS_DRIVABLE:
                for c in range(4):
                    if row[b + c]:
                        corner_drivable[state, c] = True
    for p in range(centre.shape[0]):
        role, row = centre_roles[p], centre[p]
        for state in range(n_states):
            if row[state]:
                if role & IS_ON_ROUTE:
                    center_on_route[state] = True
                if role & IS_INTERSECTION:
                    out[3, state] = True
    for p in range(axle.shape[0]):
        for state in range(n_states):
            if axle[p, state]:
                out[4, state] = True
    for state in range(n_states):
        out[0, state] = lanes_touched[state] > 1 and not lane_holds_all[state]
        drivable_corners = 0
        for c in range(4):
            drivable_corners += corner_drivable[state, c]
        out[1, state] = drivable_corners < 4
        out[2, state] = not center_on_route[state] if any_on_route else True
    return out
