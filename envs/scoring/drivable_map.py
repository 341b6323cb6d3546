"""The drivable-area map NAVSIM builds around the ego (`PDMDrivableMap.from_simulation`).

Polygons are kept in upstream order (roadblocks; the lanes of every roadblock and roadblock
connector; intersections; carparks) with one layer code each. Point tests follow GEOS's strict
interior (shapely `contains_xy`, as upstream's `shapely.vectorized.contains`): a compiled
crossing-number test decides every point that is clearly inside or outside, and the few points
within rounding distance of an edge are handed to GEOS, whose robust predicates settle them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import shapely

from navplan.envs.constants import MAP_RADIUS
from navplan.envs.scene import MapData

ROADBLOCK, LANE, LANE_CONNECTOR, INTERSECTION, CARPARK_AREA = range(5)
DRIVABLE_LAYERS = (ROADBLOCK, INTERSECTION, CARPARK_AREA)
LANE_LAYERS = (LANE, LANE_CONNECTOR)


@dataclass(frozen=True)
class DrivableMap:
    tokens: tuple[str, ...]
    layers: np.ndarray  # [P] layer code
    polygons: np.ndarray  # [P] shapely Polygon (prepared)
    bounds: np.ndarray  # [P, 4] xmin, ymin, xmax, ymax
    vertices: np.ndarray  # [V, 2] every exterior ring, concatenated
    offsets: np.ndarray  # [P + 1] ring p is vertices[offsets[p]:offsets[p + 1]]

    def indices(self, layers: tuple[int, ...]) -> np.ndarray:
        cache = self.__dict__.setdefault("_indices", {})
        if layers not in cache:
            cache[layers] = np.flatnonzero(np.isin(self.layers, layers))
        return cache[layers]

    def points_in_polygons(self, points: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        """Strict-interior membership [len(indices), N] of points [N, 2]."""
        indices = np.arange(len(self.tokens)) if indices is None else np.asarray(indices, dtype=np.int64)
        if len(points) == 0 or len(indices) == 0:
            return np.zeros((len(indices), len(points)), dtype=bool)
        x = np.ascontiguousarray(points[:, 0], dtype=np.float64)
        y = np.ascontiguousarray(points[:, 1], dtype=np.float64)
        state = _crossing_test(x, y, self.vertices, self.offsets, self.bounds, indices)
        unsure_rows, unsure_points = np.nonzero(state == UNSURE)
        for row in np.unique(unsure_rows):
            cols = unsure_points[unsure_rows == row]
            state[row, cols] = shapely.contains_xy(self.polygons[indices[row]], x[cols], y[cols])
        return state == INSIDE

    def any_contains(self, points: np.ndarray, layers: tuple[int, ...]) -> np.ndarray:
        """Whether each point [N, 2] lies strictly inside some polygon of the layers."""
        return self.points_in_polygons(points, self.indices(layers)).any(axis=0)


def build_drivable_map(map_data: MapData, center_xy: np.ndarray, radius: float = MAP_RADIUS) -> DrivableMap:
    """Objects whose polygon meets the square [x +- r] x [y +- r] (nuPlan `get_proximal_map_objects`)."""
    patch = shapely.box(center_xy[0] - radius, center_xy[1] - radius, center_xy[0] + radius, center_xy[1] + radius)
    lanes = map_data.lane_by_id()
    tokens: list[str] = []
    layers: list[int] = []
    shapes: list[shapely.Polygon] = []

    def near(ring: np.ndarray) -> bool:
        return bool(shapely.intersects(shapely.Polygon(ring), patch))

    blocks = [b for b in map_data.roadblocks if near(b.polygon)]
    for block in blocks:
        if not block.connector:
            tokens.append(block.id), layers.append(ROADBLOCK), shapes.append(shapely.Polygon(block.polygon))
    for connector in (False, True):
        for block in blocks:
            if block.connector != connector:
                continue
            for lane_id in block.lanes:
                if lane_id in lanes:
                    tokens.append(lane_id)
                    layers.append(LANE_CONNECTOR if connector else LANE)
                    shapes.append(shapely.Polygon(lanes[lane_id].polygon))
    for layer, areas in ((INTERSECTION, map_data.intersections), (CARPARK_AREA, map_data.carpark_areas)):
        for area in areas:
            if near(area.polygon):
                tokens.append(area.id), layers.append(layer), shapes.append(shapely.Polygon(area.polygon))
    geometries = np.array(shapes, dtype=object)
    shapely.prepare(geometries)
    bounds = shapely.bounds(geometries) if len(geometries) else np.zeros((0, 4))
    rings = [shapely.get_coordinates(shape.exterior) for shape in shapes]
    vertices = np.ascontiguousarray(np.concatenate(rings) if rings else np.zeros((0, 2)), dtype=np.float64)
    offsets = np.cumsum([0] + [len(ring) for ring in rings]).astype(np.int64)
    return DrivableMap(
        tuple(tokens), np.array(layers, dtype=np.int64), geometries, np.ascontiguousarray(bounds), vertices, offsets
    )


OUTSIDE, INSIDE, UNSURE = 0, 1, 2
_EDGE_TOLERANCE = 1e-9  # relative: |cross product| below this x edge length x coordinate scale


@numba.njit(cache=True)
def _crossing_test(x, y, vertices, offsets, bounds, indices):
    """[len(indices), N] int8: OUTSIDE, INSIDE, or UNSURE (within rounding distance of an edge).

    Points are sorted by y once; each edge then visits only the points in its own y band (a
    binary search), so the cost is edges x nearby points, not edges x all points."""
    out = np.zeros((len(indices), len(x)), dtype=np.int8)
    order = np.argsort(y, kind="mergesort")
    ys, xs = y[order], x[order]
    for row in range(len(indices)):
        p = indices[row]
        xmin, ymin, xmax, ymax = bounds[p, 0], bounds[p, 1], bounds[p, 2], bounds[p, 3]
        lo, hi = np.searchsorted(ys, ymin, "left"), np.searchsorted(ys, ymax, "right")
        if lo >= hi:
            continue
        scale = max(abs(xmin), abs(xmax), abs(ymin), abs(ymax)) + 1.0
        slack = 1e-4 * scale  # far above any edge tolerance, so the skips never hide an edge case
        start, end = offsets[p], offsets[p + 1]
        for v in range(start, end):
            w = v + 1 if v + 1 < end else start
            ax, ay, bx, by = vertices[v, 0], vertices[v, 1], vertices[w, 0], vertices[w, 1]
            band_lo = max(lo, np.searchsorted(ys, min(ay, by) - slack, "left"))
            band_hi = min(hi, np.searchsorted(ys, max(ay, by) + slack, "right"))
            tol = _EDGE_TOLERANCE * (abs(bx - ax) + abs(by - ay)) * scale
            reach = max(ax, bx) + slack
            for q in range(band_lo, band_hi):
                px = xs[q]
                if px > reach or px < xmin or px > xmax:
                    continue  # edge wholly to the left (the rightward ray misses it), or outside the box
                j = order[q]
                if out[row, j] == UNSURE:
                    continue
                py = ys[q]
                cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
                if (
                    abs(cross) <= tol
                    and min(ax, bx) - tol <= px <= max(ax, bx) + tol
                    and min(ay, by) - tol <= py <= max(ay, by) + tol
                ):
                    out[row, j] = UNSURE
                elif (ay <= py < by and cross > 0.0) or (by <= py < ay and cross < 0.0):
                    out[row, j] = INSIDE - out[row, j]  # toggle OUTSIDE <-> INSIDE
    return out
