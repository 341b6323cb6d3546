"""LK, lane keeping (v2): 0 once the box centre stays more than 0.5 m from the centreline for
20 consecutive steps; steps with the centre inside an intersection neither count nor reset."""

from __future__ import annotations

import numba
import numpy as np

from navplan.data.constants import LANE_KEEPING_DEVIATION_M, LANE_KEEPING_STEPS
from navplan.scoring.route import Centerline


def lane_keeping(centerline: Centerline, centers: np.ndarray, in_intersection: np.ndarray) -> np.ndarray:
    """centers [K, S, 2], in_intersection [K, S] -> LK [K] in {0, 1}."""
    k, s = in_intersection.shape
    far = centerline.farther_than(centers.reshape(-1, 2), LANE_KEEPING_DEVIATION_M).reshape(k, s)
    return _keeps_lane(far, np.ascontiguousarray(in_intersection), LANE_KEEPING_STEPS)


@numba.njit(cache=True)
def _keeps_lane(far, in_intersection, limit):
    k, s = far.shape
    out = np.ones(k)
    for p in range(k):
        counter = 0
        for step in range(s):
            if in_intersection[p, step]:
                continue
            counter = counter + 1 if far[p, step] else 0
            if counter >= limit:
                out[p] = 0.0
                break
    return out
