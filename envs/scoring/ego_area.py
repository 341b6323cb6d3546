"""Ego-area flags per (plan, step) (`PDMScorer._calculate_ego_area`): in multiple lanes, off the
drivable area, in oncoming traffic (centre in no on-route lane), centre / rear axle in an intersection.

The point tests give one membership row per map polygon; one compiled pass folds them into the
five flags by each polygon's role (lane, on-route lane, drivable, intersection).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from navplan.envs.scoring.drivable_map import (
    DRIVABLE_LAYERS,
    INTERSECTION,
    LANE_LAYERS,
    DrivableMap,
)

IS_LANE, IS_ON_ROUTE, IS_DRIVABLE, IS_INTERSECTION = 1, 2, 4, 8
POINTS_PER_STATE = 6  # FL, RL, RR, FR, centre, rear axle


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
    """coords [K, S, 5, 2] (FL, RL, RR, FR, centre); rear_axle [K, S, 2]."""
    k, s = coords.shape[:2]
    points = np.concatenate([coords, rear_axle[:, :, None, :]], axis=2)  # [K, S, 6, 2]
    roles = polygon_roles(drivable, frozenset(route_lane_ids))
    passes = [
        _fold_flags(drivable.points_in_polygons(points[a : a + PLANS_PER_PASS].reshape(-1, 2)), roles, n * s)
        for a, n in ((a, min(PLANS_PER_PASS, k - a)) for a in range(0, max(k, 1), PLANS_PER_PASS))
    ]  # each pass: [P, plans * S * 6] memberships folded to [5, plans * S]
    flags = (passes[0] if len(passes) == 1 else np.concatenate(passes, axis=1)).reshape(5, k, s)
    return EgoArea(*flags)


@numba.njit(cache=True)
def _fold_flags(inside, roles, n_states):
    """inside [P, n_states * 6] -> [5, n_states]: multiple lanes, non-drivable, oncoming, centre and
    rear axle in an intersection (upstream's reductions, polygon by polygon)."""
    lanes_touched = np.zeros(n_states, np.int64)
    lane_holds_all = np.zeros(n_states, np.bool_)
    corner_drivable = np.zeros((n_states, 4), np.bool_)
    center_on_route = np.zeros(n_states, np.bool_)
    out = np.zeros((5, n_states), np.bool_)
    any_on_route = False
    for p in range(inside.shape[0]):
        role = roles[p]
        row = inside[p]
        for state in range(n_states):
            b = state * POINTS_PER_STATE
            if role & IS_LANE:
                corners = np.int64(row[b]) + row[b + 1] + row[b + 2] + row[b + 3]
                if corners > 0:
                    lanes_touched[state] += 1
                if corners == 4:
                    lane_holds_all[state] = True
                if role & IS_ON_ROUTE and row[b + 4]:
                    center_on_route[state] = True
            if role & IS_DRIVABLE:
                for c in range(4):
                    if row[b + c]:
                        corner_drivable[state, c] = True
            if role & IS_INTERSECTION:
                if row[b + 4]:
                    out[3, state] = True
                if row[b + 5]:
                    out[4, state] = True
        if role & IS_ON_ROUTE:
            any_on_route = True
    for state in range(n_states):
        out[0, state] = lanes_touched[state] > 1 and not lane_holds_all[state]
        drivable_corners = 0
        for c in range(4):
            drivable_corners += corner_drivable[state, c]
        out[1, state] = drivable_corners < 4
        out[2, state] = not center_on_route[state] if any_on_route else True
    return out
