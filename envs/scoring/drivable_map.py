"""The drivable-area map NAVSIM builds around the ego (`PDMDrivableMap.from_simulation`).

Polygons are kept in upstream order (roadblocks; the lanes of every roadblock and roadblock
connector; intersections; carparks) with one layer code each. Point tests use GEOS's strict
interior (shapely `contains_xy`), as upstream's `shapely.vectorized.contains`, behind a
bounding-box pre-filter so that only nearby polygons are asked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from envs.constants import MAP_RADIUS
from envs.scene import MapData

ROADBLOCK, LANE, LANE_CONNECTOR, INTERSECTION, CARPARK_AREA = range(5)
DRIVABLE_LAYERS = (ROADBLOCK, INTERSECTION, CARPARK_AREA)
LANE_LAYERS = (LANE, LANE_CONNECTOR)


@dataclass(frozen=True)
class DrivableMap:
    tokens: tuple[str, ...]
    layers: np.ndarray  # [P] layer code
    polygons: np.ndarray  # [P] shapely Polygon (prepared)
    bounds: np.ndarray  # [P, 4] xmin, ymin, xmax, ymax

    def indices(self, layers: tuple[int, ...]) -> np.ndarray:
        cache = self.__dict__.setdefault("_indices", {})
        if layers not in cache:
            cache[layers] = np.flatnonzero(np.isin(self.layers, layers))
        return cache[layers]

    def points_in_polygons(self, points: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        """Strict-interior membership [len(indices), N] of points [N, 2]."""
        indices = np.arange(len(self.tokens)) if indices is None else indices
        out = np.zeros((len(indices), len(points)), dtype=bool)
        x, y = points[:, 0], points[:, 1]
        if len(points) == 0:
            return out
        px0, py0, px1, py1 = x.min(), y.min(), x.max(), y.max()
        for row, i in enumerate(indices):
            xmin, ymin, xmax, ymax = self.bounds[i]
            if xmin > px1 or xmax < px0 or ymin > py1 or ymax < py0:
                continue
            near = np.flatnonzero((x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax))
            if len(near):
                out[row, near] = shapely.contains_xy(self.polygons[i], x[near], y[near])
        return out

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
    return DrivableMap(tuple(tokens), np.array(layers, dtype=np.int64), geometries, bounds)
