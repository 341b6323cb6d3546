"""The drivable-area map NAVSIM builds around the ego (`PDMDrivableMap.from_simulation`).

Polygons are kept in upstream order (roadblocks; the lanes of every roadblock and roadblock
connector; intersections; carparks) with one layer code each. Point tests follow GEOS's strict
interior (shapely `contains_xy`, as upstream's `shapely.vectorized.contains`): a compiled
crossing-number test decides every point that is clearly inside or outside, and the few points
within rounding distance of an edge are handed to GEOS, whose robust predicates settle them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np
import shapely

from navplan.data.constants import MAP_RADIUS
from navplan.data.scene import CARPARK_AREA, INTERSECTION, LANE, LANE_CONNECTOR, ROADBLOCK, MapData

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

    @cached_property
    def edge_chunks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(chunk bounds [C, 4], first chunk of each polygon [P + 1], each polygon's longest edge
        [P] as |dx| + |dy|): each ring's edges in runs of EDGE_CHUNK with their bounding box, so a
        point test skips the runs far from every point, by a margin that covers its edge tolerance."""
        return _edge_chunks(self.vertices, self.offsets)

    @cached_property
    def all_indices(self) -> np.ndarray:
        return np.arange(len(self.tokens))

    def indices(self, layers: tuple[int, ...]) -> np.ndarray:
        cache = self.__dict__.setdefault("_indices", {})
        if layers not in cache:
            cache[layers] = np.flatnonzero(np.isin(self.layers, layers))
        return cache[layers]

    def points_in_polygons(self, points: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        """Strict-interior membership [len(indices), N] of points [N, 2]."""
        indices = self.all_indices if indices is None else np.asarray(indices, dtype=np.int64)
        if len(points) == 0 or len(indices) == 0:
            return np.zeros((len(indices), len(points)), dtype=bool)
        x = np.ascontiguousarray(points[:, 0], dtype=np.float64)
        y = np.ascontiguousarray(points[:, 1], dtype=np.float64)
        chunk_bounds, chunk_offsets, longest_edge = self.edge_chunks
        state, unsure = _crossing_test(
            x, y, self.vertices, self.offsets, self.bounds, chunk_bounds, chunk_offsets, longest_edge, indices
        )
        if unsure:  # rare: only points within rounding distance of an edge
            unsure_rows, unsure_points = np.nonzero(state == UNSURE)
            for row in np.unique(unsure_rows):
                cols = unsure_points[unsure_rows == row]
                state[row, cols] = shapely.contains_xy(self.polygons[indices[row]], x[cols], y[cols])
        return state.view(np.bool_)  # OUTSIDE, INSIDE = 0, 1: the bytes are already the booleans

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
    return drivable_map_of(tokens, layers, shapes)


def drivable_map_of(tokens: list[str], layers: list[int], shapes: list[shapely.Polygon]) -> DrivableMap:
    """The map of these polygons in this order (a metric cache's `PDMDrivableMap`, or one built above)."""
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


EDGE_CHUNK = 16  # edges per culling run


@numba.njit(cache=True)
def _edge_chunks(vertices, offsets):
    n_polygons = len(offsets) - 1
    chunk_offsets = np.zeros(n_polygons + 1, np.int64)
    for p in range(n_polygons):
        edges = offsets[p + 1] - offsets[p]
        chunk_offsets[p + 1] = chunk_offsets[p] + (edges + EDGE_CHUNK - 1) // EDGE_CHUNK
    bounds = np.empty((chunk_offsets[-1], 4))
    longest = np.zeros(n_polygons)
    for p in range(n_polygons):
        start, end = offsets[p], offsets[p + 1]
        for v in range(start, end):
            w = v + 1 if v + 1 < end else start
            longest[p] = max(longest[p], abs(vertices[w, 0] - vertices[v, 0]) + abs(vertices[w, 1] - vertices[v, 1]))
        for c in range(chunk_offsets[p + 1] - chunk_offsets[p]):
            xmin = ymin = np.inf
            xmax = ymax = -np.inf
            for v in range(start + c * EDGE_CHUNK, min(start + (c + 1) * EDGE_CHUNK, end)):
                w = v + 1 if v + 1 < end else start
                for u in (v, w):
                    xmin, xmax = min(xmin, vertices[u, 0]), max(xmax, vertices[u, 0])
                    ymin, ymax = min(ymin, vertices[u, 1]), max(ymax, vertices[u, 1])
            bounds[chunk_offsets[p] + c] = (xmin, ymin, xmax, ymax)
    return bounds, chunk_offsets, longest


BUCKET_HEIGHT = 0.25  # m: points are bucketed by y, so an edge visits only the points of its own y band


@numba.njit(cache=True)
def _crossing_test(x, y, vertices, offsets, bounds, chunk_bounds, chunk_offsets, longest_edge, indices):
    """([len(indices), N] int8: OUTSIDE, INSIDE, or UNSURE (within rounding distance of an edge),
    the number of UNSURE entries).

    Points are bucketed by y once (a counting sort, linear in N); each edge then visits only the
    buckets of its own y band and keeps the points inside the band exactly, so the cost is
    edges x nearby points, not edges x all points. Runs of EDGE_CHUNK edges whose box (with the
    slack) misses the points' y range, or lies wholly left of every point, are skipped whole.
    Which points an edge visits does not change their result: a point outside an edge's band, or
    right of it, can neither cross nor touch it."""
    n = len(x)
    out = np.zeros((len(indices), n), dtype=np.int8)
    if n == 0:
        return out, 0
    y_low, y_high = y.min(), y.max()
    x_low, x_high = x.min(), x.max()
    n_buckets = min(n, int((y_high - y_low) / BUCKET_HEIGHT) + 1)
    height = (y_high - y_low) / n_buckets + 1e-12
    bucket = np.minimum(((y - y_low) / height).astype(np.int64), n_buckets - 1)
    starts = np.zeros(n_buckets + 1, np.int64)
    for q in range(n):
        starts[bucket[q] + 1] += 1
    for b in range(n_buckets):
        starts[b + 1] += starts[b]
    fill = starts[:-1].copy()
    order = np.empty(n, np.int64)
    for q in range(n):
        order[fill[bucket[q]]] = q
        fill[bucket[q]] += 1
    points = np.empty((n, 2))
    points[:, 0], points[:, 1] = x[order], y[order]
    grid = (y_low, y_high, height)
    # each bucket's x extent: a polygon, a run or an edge whose bands hold no point left of it is skipped
    bucket_x = np.empty((n_buckets, 2))
    bucket_x[:, 0], bucket_x[:, 1] = np.inf, -np.inf
    for q in range(n):
        b = bucket[order[q]]
        bucket_x[b, 0] = min(bucket_x[b, 0], points[q, 0])
        bucket_x[b, 1] = max(bucket_x[b, 1], points[q, 0])
    unsure = 0
    for row in range(len(indices)):
        p = indices[row]
        box = bounds[p]
        if box[3] < y_low or box[1] > y_high or box[2] < x_low or box[0] > x_high:
            continue
        scale = max(abs(box[0]), abs(box[2]), abs(box[1]), abs(box[3])) + 1.0
        # twice the widest UNSURE zone of the polygon's edges, plus rounding: the skips never hide an
        # edge case, and stay centimetres wide at UTM coordinates (a fixed share of the scale would not)
        slack = 2.0 * _EDGE_TOLERANCE * longest_edge[p] * scale + 1e-12 * scale
        seen_low, seen_high = _x_extent(bucket_x, grid, box[1], box[3])
        if seen_high < box[0] or seen_low > box[2]:
            continue  # no point within the polygon's box
        for chunk in range(chunk_offsets[p], chunk_offsets[p + 1]):
            run = chunk_bounds[chunk]
            if run[1] - slack > y_high or run[3] + slack < y_low or run[2] + slack < x_low:
                continue
            seen_low, seen_high = _x_extent(bucket_x, grid, max(box[1], run[1] - slack), min(box[3], run[3] + slack))
            if seen_low > run[2] + slack or seen_high < box[0] or seen_low > box[2]:
                continue  # every point of the run's band is right of it or outside the polygon's box
            first_edge = offsets[p] + (chunk - chunk_offsets[p]) * EDGE_CHUNK
            edges = (first_edge, min(first_edge + EDGE_CHUNK, offsets[p + 1]), offsets[p], offsets[p + 1])
            unsure += _visit_edges(out[row], points, order, starts, vertices, edges, box, scale, slack, grid)
    return out, unsure


@numba.njit(cache=True)
def _x_extent(bucket_x, grid, low, high):
    """(min, max) x of the points in the buckets that cover y in [low, high] (a superset of them)."""
    y_low, y_high, height = grid
    n_buckets = bucket_x.shape[0]
    if low > y_high or high < y_low or low > high:
        return np.inf, -np.inf
    first = max(0, min(n_buckets - 1, int((low - y_low) / height) - 1))
    last = max(0, min(n_buckets - 1, int((high - y_low) / height) + 1))
    seen_low, seen_high = np.inf, -np.inf
    for b in range(first, last + 1):
        seen_low, seen_high = min(seen_low, bucket_x[b, 0]), max(seen_high, bucket_x[b, 1])
    return seen_low, seen_high


@numba.njit(cache=True)
def _visit_edges(state, points, order, starts, vertices, edges, box, scale, slack, grid):
    """The crossing test of one run of a ring's edges against the points in their y bands; updates
    `state` (one polygon's row) and returns how many points it marked UNSURE."""
    first_edge, last_edge, ring_start, ring_end = edges
    xmin, ymin, xmax, ymax = box[0], box[1], box[2], box[3]
    y_low, y_high, height = grid
    n_buckets = len(starts) - 1
    unsure = 0
    for v in range(first_edge, last_edge):
        w = v + 1 if v + 1 < ring_end else ring_start
        ax, ay, bx, by = vertices[v, 0], vertices[v, 1], vertices[w, 0], vertices[w, 1]
        band_low = max(ymin, min(ay, by) - slack)
        band_high = min(ymax, max(ay, by) + slack)
        if band_low > y_high or band_high < y_low or band_low > band_high:
            continue
        # the buckets' own formula, monotone in y: a point of the band lies in buckets first..last
        first = max(0, min(n_buckets - 1, int((band_low - y_low) / height)))
        last = max(0, min(n_buckets - 1, int((band_high - y_low) / height)))
        tol = _EDGE_TOLERANCE * (abs(bx - ax) + abs(by - ay)) * scale
        reach = max(ax, bx) + slack
        for q in range(starts[first], starts[last + 1]):
            py = points[q, 1]
            if py < band_low or py > band_high:
                continue
            px = points[q, 0]
            if px > reach or px < xmin or px > xmax:
                continue  # edge wholly to the left (the rightward ray misses it), or outside the box
            j = order[q]
            if state[j] == UNSURE:
                continue
            cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
            if (
                abs(cross) <= tol
                and min(ax, bx) - tol <= px <= max(ax, bx) + tol
                and min(ay, by) - tol <= py <= max(ay, by) + tol
            ):
                state[j] = UNSURE
                unsure += 1
            elif (ay <= py < by and cross > 0.0) or (by <= py < ay and cross < 0.0):
                state[j] = INSIDE - state[j]  # toggle OUTSIDE <-> INSIDE
    return unsure
