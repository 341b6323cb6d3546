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
def _measure_along(px, py, ax, ay, bx, by, start, length):
    """GEOS `segmentNearestMeasure` with `LineSegment::projectionFactor`: the arc length of the
    point's projection onto the segment that starts `start` along the line."""
    if px == ax and py == ay:
        factor = 0.0
    elif px == bx and py == by:
        factor = 1.0
    else:
        dx, dy = bx - ax, by - ay
        len2 = dx * dx + dy * dy
        factor = ((px - ax) * dx + (py - ay) * dy) / len2 if len2 > 0.0 else np.nan
    if factor <= 0.0:
        return start
    if factor <= 1.0:
        return start + factor * length
    return start + length


@numba.njit(cache=True)
def segment_starts(vertices):
    """[V] the arc length where each segment starts, summed in order as GEOS does, and the lengths."""
    n = vertices.shape[0]
    starts, lengths = np.zeros(n), np.zeros(n)
    total = 0.0
    for i in range(n - 1):
        ax, ay, bx, by = vertices[i, 0], vertices[i, 1], vertices[i + 1, 0], vertices[i + 1, 1]
        lengths[i] = math.sqrt((ax - bx) * (ax - bx) + (ay - by) * (ay - by))
        starts[i] = total
        total += lengths[i]
    return starts, lengths


@numba.njit(cache=True)
def project_points(vertices, points, runs, starts, lengths):
    """Arc length along the polyline vertices [V, 2] of the nearest point to each of points [N, 2]:
    GEOS `LengthIndexOfPoint::indexOfFromStart`, the first segment of least distance wins. The
    least distance is found nearest run first, skipping runs farther than it (`distance_to_points`),
    then the first segment at that distance in line order gives the measure: GEOS's to the bit."""
    out = np.empty(points.shape[0])
    best = distance_to_points(vertices, points, runs)
    n_runs = runs.shape[0]
    for q in range(points.shape[0]):
        px, py = points[q, 0], points[q, 1]
        limit = best[q] * (1.0 + 1e-9) + 1e-9
        out[q] = -1.0
        for r in range(n_runs):
            dx = max(runs[r, 0] - px, 0.0, px - runs[r, 2])
            dy = max(runs[r, 1] - py, 0.0, py - runs[r, 3])
            if math.sqrt(dx * dx + dy * dy) > limit:
                continue
            found = False
            for i in range(r * RUN, min((r + 1) * RUN, vertices.shape[0] - 1)):
                ax, ay, bx, by = vertices[i, 0], vertices[i, 1], vertices[i + 1, 0], vertices[i + 1, 1]
                if _point_to_segment(px, py, ax, ay, bx, by) == best[q]:
                    out[q] = _measure_along(px, py, ax, ay, bx, by, starts[i], lengths[i])
                    found = True
                    break
            if found:
                break
    return out


RUN = 16  # segments per bounding box of the distance search


@numba.njit(cache=True)
def segment_runs(vertices):
    """[R, 4] bounding boxes (xmin, ymin, xmax, ymax) of the polyline's runs of RUN segments."""
    n_runs = max(1, (vertices.shape[0] - 1 + RUN - 1) // RUN)
    out = np.empty((n_runs, 4))
    for r in range(n_runs):
        first, last = r * RUN, min((r + 1) * RUN, vertices.shape[0] - 1)
        xmin = ymin = np.inf
        xmax = ymax = -np.inf
        for i in range(first, last + 1):
            xmin, xmax = min(xmin, vertices[i, 0]), max(xmax, vertices[i, 0])
            ymin, ymax = min(ymin, vertices[i, 1]), max(ymax, vertices[i, 1])
        out[r] = (xmin, ymin, xmax, ymax)
    return out


@numba.njit(cache=True)
def distance_to_points(vertices, points, runs):
    """Least distance from each of points [N, 2] to the polyline vertices [V, 2] (GEOS's
    point-to-segment distance, minimised over the segments). Runs of segments are searched nearest
    box first, and a run whose box is farther than the best distance found (by more than rounding)
    is skipped: its segments cannot hold the minimum, so the minimum is GEOS's to the bit."""
    out = np.empty(points.shape[0])
    n_runs = runs.shape[0]
    bound = np.empty(n_runs)
    for q in range(points.shape[0]):
        px, py = points[q, 0], points[q, 1]
        for r in range(n_runs):
            dx = max(runs[r, 0] - px, 0.0, px - runs[r, 2])
            dy = max(runs[r, 1] - py, 0.0, py - runs[r, 3])
            bound[r] = math.sqrt(dx * dx + dy * dy)
        best = np.inf
        for r in np.argsort(bound):
            if bound[r] > best * (1.0 + 1e-9) + 1e-9:
                break
            for i in range(r * RUN, min((r + 1) * RUN, vertices.shape[0] - 1)):
                d = _point_to_segment(px, py, vertices[i, 0], vertices[i, 1], vertices[i + 1, 0], vertices[i + 1, 1])
                best = min(best, d)
        out[q] = best
    return out


@numba.njit(cache=True)
def farther_than(vertices, points, runs, limit):
    """Whether each of points [N, 2] lies farther than `limit` from the polyline: the same as
    `distance_to_points(...) > limit` to the bit (every segment distance is GEOS's, compared with
    the limit), but a point stops at the first segment within the limit and skips every run whose
    box lies beyond it (by more than rounding), with no sort of the runs."""
    out = np.empty(points.shape[0], dtype=np.bool_)
    n_runs = runs.shape[0]
    slack = limit * (1.0 + 1e-9) + 1e-9
    for q in range(points.shape[0]):
        px, py = points[q, 0], points[q, 1]
        far = True
        for r in range(n_runs):
            dx = max(runs[r, 0] - px, 0.0, px - runs[r, 2])
            dy = max(runs[r, 1] - py, 0.0, py - runs[r, 3])
            if dx > slack or dy > slack or math.sqrt(dx * dx + dy * dy) > slack:
                continue
            for i in range(r * RUN, min((r + 1) * RUN, vertices.shape[0] - 1)):
                d = _point_to_segment(px, py, vertices[i, 0], vertices[i, 1], vertices[i + 1, 0], vertices[i + 1, 1])
                if d <= limit:
                    far = False
                    break
            if not far:
                break
        out[q] = far
    return out
