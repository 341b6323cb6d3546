"""Separating-axis tests for the rectangles the scorer compares (ego box vs agent boxes).

shapely's `intersects` on two rectangles is true when they share any point, touching included;
for convex shapes that is exactly "no separating axis" with closed intervals.
"""

from __future__ import annotations

from enum import IntEnum

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _separated_on(ax: float, ay: float, p, q) -> bool:
    pmin = pmax = p[0, 0] * ax + p[0, 1] * ay
    for i in range(1, p.shape[0]):
        v = p[i, 0] * ax + p[i, 1] * ay
        pmin = min(pmin, v)
        pmax = max(pmax, v)
    qmin = qmax = q[0, 0] * ax + q[0, 1] * ay
    for i in range(1, q.shape[0]):
        v = q[i, 0] * ax + q[i, 1] * ay
        qmin = min(qmin, v)
        qmax = max(qmax, v)
    return pmax < qmin or qmax < pmin


@numba.njit(cache=True)
def _separated_by_edges_of(poly, p, q) -> bool:
    n = poly.shape[0]
    for i in range(n):
        j = (i + 1) % n
        ex, ey = poly[j, 0] - poly[i, 0], poly[j, 1] - poly[i, 1]
        if ex == 0.0 and ey == 0.0:
            continue
        if _separated_on(-ey, ex, p, q):
            return True
    return False


@numba.njit(cache=True)
def convex_intersects(p, q) -> bool:
    """Whether convex polygons p [N, 2] and q [M, 2] (corners in order) share a point."""
    return not (_separated_by_edges_of(p, p, q) or _separated_by_edges_of(q, p, q))


@numba.njit(cache=True, error_model="numpy")
def relative_angle(x: float, y: float, heading: float, px: float, py: float) -> float:
    """nuPlan's `_get_agent_relative_angle`: arccos of the ego heading vs the direction to a point
    (NaN when the point is the rear axle itself, so neither "ahead" nor "behind")."""
    dx, dy = px - x, py - y
    norm = np.sqrt(dx * dx + dy * dy)
    dot = np.cos(heading) * (dx / norm) + np.sin(heading) * (dy / norm)
    return np.arccos(dot) if -1.0 <= dot <= 1.0 else np.nan


class Circle(IntEnum):
    """A bounding circle's numbers [..., 3]."""

    X = 0
    Y = 1
    RADIUS = 2


@numba.njit(cache=True)
def box_circles(corners):
    """Bounding circles [..., 3] (cx, cy, r) of boxes [..., 4, 2], for a cheap reject."""
    flat = corners.reshape(-1, 4, 2)
    out = np.zeros((flat.shape[0], 3))
    for i in range(flat.shape[0]):
        cx = (flat[i, 0, 0] + flat[i, 1, 0] + flat[i, 2, 0] + flat[i, 3, 0]) / 4.0
        cy = (flat[i, 0, 1] + flat[i, 1, 1] + flat[i, 2, 1] + flat[i, 3, 1]) / 4.0
        r = 0.0
        for c in range(4):
            r = max(r, (flat[i, c, 0] - cx) ** 2 + (flat[i, c, 1] - cy) ** 2)
        out[i, Circle.X], out[i, Circle.Y], out[i, Circle.RADIUS] = cx, cy, np.sqrt(r) + 1e-9
    return out.reshape(corners.shape[:-2] + (3,))


CULL_CHUNK = 8  # steps per culling window: agents whose boxes stay away from the ego's over a window are skipped
CULL_SLACK = 1e-6  # m added to every culling box, far above rounding, so culling never hides a contact


@numba.njit(cache=True)
def window_boxes(corners, valid, chunk, reach):
    """[A, C, 4] (xmin, ymin, xmax, ymax) of each agent's valid boxes over the steps
    [c * chunk, c * chunk + chunk + reach) of window c; an empty window has xmin > xmax."""
    n_agents, steps = corners.shape[0], corners.shape[1]
    n_chunks = (steps + chunk - 1) // chunk
    out = np.empty((n_agents, n_chunks, 4))
    for a in range(n_agents):
        for c in range(n_chunks):
            xmin = ymin = np.inf
            xmax = ymax = -np.inf
            for k in range(c * chunk, min(c * chunk + chunk + reach, steps)):
                if not valid[a, k]:
                    continue
                for i in range(4):
                    xmin = min(xmin, corners[a, k, i, 0])
                    xmax = max(xmax, corners[a, k, i, 0])
                    ymin = min(ymin, corners[a, k, i, 1])
                    ymax = max(ymax, corners[a, k, i, 1])
            out[a, c, 0], out[a, c, 1] = xmin - CULL_SLACK, ymin - CULL_SLACK
            out[a, c, 2], out[a, c, 3] = xmax + CULL_SLACK, ymax + CULL_SLACK
    return out


@numba.njit(cache=True, inline="always")
def boxes_overlap(a, xmin, ymin, xmax, ymax) -> bool:
    """Whether box a (xmin, ymin, xmax, ymax) meets the closed box given, edges included."""
    return a[0] <= xmax and xmin <= a[2] and a[1] <= ymax and ymin <= a[3]
