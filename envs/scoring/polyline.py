"""Point-to-polyline measures compiled, with GEOS's arithmetic (what shapely's
`line_locate_point` and `distance` run for a point and a LineString), so they agree with it to the
last bit or within rounding, without a GEOS call and a Point object per query.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _point_to_segment(px, py, ax, ay, bx, by):
    """GEOS `Distance::pointToSegment`."""
    if ax == bx and ay == by:
        return math.sqrt((px - ax) ** 2 + (py - ay) ** 2)
    len2 = (bx - ax) * (bx - ax) + (by - ay) * (by - ay)
    r = ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / len2
    if r <= 0.0:
        return math.sqrt((px - ax) ** 2 + (py - ay) ** 2)
    if r >= 1.0:
        return math.sqrt((px - bx) ** 2 + (py - by) ** 2)
    s = ((ay - py) * (bx - ax) - (ax - px) * (by - ay)) / len2
    return abs(s) * math.sqrt(len2)


@numba.njit(cache=True)
def project_points(vertices, points):
    """Arc length along the polyline vertices [V, 2] of the nearest point to each of points [N, 2]:
    GEOS `LengthIndexOfPoint::indexOfFromStart` (the first segment of least distance wins)."""
    out = np.empty(points.shape[0])
    for q in range(points.shape[0]):
        px, py = points[q, 0], points[q, 1]
        best_distance = np.inf
        measure = -1.0
        start = 0.0
        for i in range(vertices.shape[0] - 1):
            ax, ay, bx, by = vertices[i, 0], vertices[i, 1], vertices[i + 1, 0], vertices[i + 1, 1]
            length = math.sqrt((ax - bx) * (ax - bx) + (ay - by) * (ay - by))
            distance = _point_to_segment(px, py, ax, ay, bx, by)
            # segmentNearestMeasure, with LineSegment::projectionFactor
            if px == ax and py == ay:
                factor = 0.0
            elif px == bx and py == by:
                factor = 1.0
            else:
                dx, dy = bx - ax, by - ay
                len2 = dx * dx + dy * dy
                factor = ((px - ax) * dx + (py - ay) * dy) / len2 if len2 > 0.0 else np.nan
            if factor <= 0.0:
                at = start
            elif factor <= 1.0:
                at = start + factor * length
            else:
                at = start + length
            if distance < best_distance and at > -1.0:
                measure = at
                best_distance = distance
            start += length
        out[q] = measure
    return out


@numba.njit(cache=True)
def distance_to_points(vertices, points):
    """Least distance from each of points [N, 2] to the polyline vertices [V, 2] (GEOS's
    point-to-segment distance, minimised over the segments)."""
    out = np.empty(points.shape[0])
    for q in range(points.shape[0]):
        px, py = points[q, 0], points[q, 1]
        best = np.inf
        for i in range(vertices.shape[0] - 1):
            d = _point_to_segment(px, py, vertices[i, 0], vertices[i, 1], vertices[i + 1, 0], vertices[i + 1, 1])
            best = min(best, d)
        out[q] = best
    return out
