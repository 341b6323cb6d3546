"""Route and centreline as NAVSIM builds them (`route_utils`, `bfs_roadblock`, `dijkstra`,
`AbstractPDMPlanner`): route correction from the ego's roadblock, the starting lane, a Dijkstra
search over the route's lanes, and the concatenated lane baselines as the centreline.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
import shapely.ops

from navplan.data.geometry import BOX_CORNERS, XY, BoxIndex, PoseIndex, ego_corners, wrap_angle
from navplan.data.scene import Lane, MapData, Roadblock
from navplan.scoring.drivable_map import LANE_LAYERS, DrivableMap
from navplan.scoring.polyline import (
    distance_to_points,
    farther_than,
    project_points,
    segment_runs,
    segment_starts,
)


def baseline_headings(points: np.ndarray) -> np.ndarray:
    """nuPlan `compute_linestring_heading`: segment headings, the last one repeated."""
    heading = np.arctan2(np.diff(points[:, 1]), np.diff(points[:, 0]))
    return np.append(heading, heading[-1])


def baseline_length(points: np.ndarray) -> float:
    """shapely's LineString length without building one: GEOS sums the segment lengths in order."""
    d = np.diff(np.asarray(points, dtype=np.float64), axis=0)
    return float(np.cumsum(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]))[-1]) if len(d) else 0.0


@dataclass(frozen=True)
class Centerline:
    """NAVSIM `PDMPath`: poses with unwrapped heading, cumulative progress, and a LineString."""

    states: np.ndarray  # [N, 3]
    progress: np.ndarray  # [N]
    linestring: shapely.LineString

    @classmethod
    def from_states(cls, states: np.ndarray) -> Centerline:
        states = states.copy()
        states[:, PoseIndex.HEADING] = np.unwrap(states[:, PoseIndex.HEADING], axis=0)
        progress = np.cumsum(np.append(0.0, np.linalg.norm(np.diff(states[:, XY], axis=0), axis=1)))
        line = shapely.LineString(states[:, XY])
        shapely.prepare(line)
        return cls(states, progress, line)

    @property
    def length(self) -> float:
        return float(self.progress[-1])

    @cached_property
    def vertices(self) -> np.ndarray:
        """[N, 2] the linestring's coordinates, contiguous, for the compiled measures."""
        return np.ascontiguousarray(self.states[:, XY], dtype=np.float64)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Arc length of the nearest point for points [N, 2] (shapely's `line_locate_point`, bit for bit)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return project_points(self.vertices, points, self.segment_runs, *self.segment_starts)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the path of points [N, 2] (shapely's `distance`, bit for bit)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return distance_to_points(self.vertices, points, self.segment_runs)

    def farther_than(self, points: np.ndarray, limit: float) -> np.ndarray:
        """`distance(points) > limit`, without finding each point's least distance."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return farther_than(self.vertices, points, self.segment_runs, float(limit))

    @cached_property
    def segment_starts(self) -> tuple[np.ndarray, np.ndarray]:
        """Where each segment starts along the path and its length (`polyline.segment_starts`)."""
        return segment_starts(self.vertices)

    @cached_property
    def segment_runs(self) -> np.ndarray:
        """The distance search's boxes of segment runs (`polyline.segment_runs`), built once."""
        return segment_runs(self.vertices)

    def interpolate(self, distances: np.ndarray) -> np.ndarray:
        """(x, y, heading) at distances along the path, clipped to [1e-5, length] as upstream."""
        d = np.clip(np.asarray(distances, dtype=np.float64), 1e-5, self.length)
        x = self.progress
        order = np.argsort(x, kind="mergesort")
        xs, ys = x[order], self.states[order]
        hi = np.clip(np.searchsorted(xs, d), 1, len(xs) - 1)
        lo = hi - 1
        slope = (ys[hi] - ys[lo]) / (xs[hi] - xs[lo])[..., None]
        out = slope * (d - xs[lo])[..., None] + ys[lo]
        out[..., PoseIndex.HEADING] = wrap_angle(out[..., PoseIndex.HEADING])
        out[np.isnan(out)] = 0.0
        return out

    def substring(self, start: float, end: float) -> shapely.LineString:
        start, end = np.clip(start, 0.0, self.length), np.clip(end, 0.0, self.length)
        inside = (start <= self.progress) & (self.progress <= end)
        coordinates = self.states[inside, XY]
        if len(coordinates) > 1:
            return shapely.LineString(coordinates)
        return shapely.ops.substring(self.linestring, start, end)


def parallel_states(states: np.ndarray, offset: float) -> np.ndarray:
    """NAVSIM `parallel_discrete_path`: shift each pose by `offset` to its left."""
    theta = states[:, PoseIndex.HEADING] + np.pi / 2
    out = states.copy()
    out[:, PoseIndex.X] = states[:, PoseIndex.X] + np.cos(theta) * offset
    out[:, PoseIndex.Y] = states[:, PoseIndex.Y] + np.sin(theta) * offset
    return out


class RouteGraph:
    """Roadblock / lane lookup over a scene map."""

    def __init__(self, map_data: MapData):
        self.map = map_data
        self.blocks: dict[str, Roadblock] = map_data.roadblock_by_id()
        self.lanes: dict[str, Lane] = map_data.lane_by_id()
        self._block_polygons = {b.id: shapely.Polygon(b.polygon) for b in map_data.roadblocks}
        self._lane_polygons = {lane.id: shapely.Polygon(lane.polygon) for lane in map_data.lanes}
        self._baselines = {
            lane.id: np.column_stack([lane.centerline, baseline_headings(lane.centerline)]) for lane in map_data.lanes
        }
        self._lengths = {lane.id: baseline_length(lane.centerline) for lane in map_data.lanes}

    def baseline(self, lane_id: str) -> np.ndarray:
        return self._baselines[lane_id]

    def lane_polygon(self, lane_id: str) -> shapely.Polygon:
        return self._lane_polygons[lane_id]

    def block_lanes(self, block_id: str) -> list[str]:
        return [lane for lane in self.blocks[block_id].lanes if lane in self.lanes]

    def route_lane_ids(self, route: list[str]) -> list[str]:
        """`_load_route_dicts`: the interior lanes of the (deduplicated) route blocks, in order."""
        lanes: dict[str, None] = {}
        for block_id in dict.fromkeys(route):
            for lane in self.block_lanes(block_id):
                lanes[lane] = None
        return list(lanes)

    # --- route correction ------------------------------------------------------------------
    def _roadblock_candidates(self, pose: np.ndarray, route: list[str]) -> tuple[str, list[str]]:
        x, y = pose[PoseIndex.X], pose[PoseIndex.Y]
        point = shapely.Point(x, y)
        patch = shapely.box(x - 1.0, y - 1.0, x + 1.0, y + 1.0)
        ordered = [b for b in self.map.roadblocks if not b.connector] + [b for b in self.map.roadblocks if b.connector]
        candidates = [b.id for b in ordered if self._block_polygons[b.id].intersects(patch)]
        if not candidates:
            for connector in (False, True):
                layer = [b.id for b in ordered if b.connector == connector]
                if layer:
                    distances = [self._block_polygons[b].distance(point) for b in layer]
                    candidates.append(layer[int(np.argmin(distances))])
        on_route, on_route_err, others, others_err = [], [], [], []
        block_disp, block_head = [], []
        for block_id in candidates:
            best_disp, best_head = np.inf, np.inf
            for lane_id in self.block_lanes(block_id):
                baseline = self._baselines[lane_id]
                distances = ((baseline[:, XY] - pose[None, XY]) ** 2.0).sum(axis=-1) ** 0.5
                nearest = int(np.argmin(distances))
                heading_error = abs(wrap_angle(baseline[nearest, PoseIndex.HEADING] - pose[PoseIndex.HEADING]))
                displacement = distances[nearest]
                if displacement < best_disp:
                    best_head, best_disp = heading_error, displacement
                if heading_error < np.pi / 4 and displacement < 3:
                    if block_id in route:
                        on_route.append(block_id), on_route_err.append(displacement)
                    else:
                        others.append(block_id), others_err.append(displacement)
            block_disp.append(best_disp)
            block_head.append(best_head)
        if on_route:
            return on_route[int(np.argmin(on_route_err))], on_route
        if others:
            return others[int(np.argmin(others_err))], others
        return candidates[int(np.argmin(block_disp))], candidates

    def _bfs(self, start: str, targets: list[str], max_depth: int, forward: bool) -> tuple[list[str], bool]:
        """`BreadthFirstSearchRoadBlock.search`, with its depth markers and parent keys."""
        queue: deque = deque([start, None])
        parent: dict[str, str | None] = {f"{start}_1": None}
        found, end, end_depth, depth = False, start, 1, 1
        while queue:
            current = queue.popleft()
            if depth > max_depth:
                break
            if current is None:
                depth += 1
                queue.append(None)
                if queue[0] is None:
                    break
                continue
            if current in targets and depth <= max_depth:
                end, end_depth, found = current, depth, True
                break
            block = self.blocks[current]
            for neighbour in block.outgoing if forward else block.incoming:
                if neighbour not in self.blocks:
                    continue
                queue.append(neighbour)
                parent[f"{neighbour}_{depth + 1}"] = current
                end, end_depth = neighbour, depth + 1
        path = [end]
        d = end_depth
        while parent.get(f"{path[-1]}_{d}") is not None:
            path.append(parent[f"{path[-1]}_{d}"])
            d -= 1
        if forward:
            path.reverse()
        return path, found

    def correct_route(self, rear_axle: np.ndarray, route_ids: list[str]) -> list[str]:
        """`route_roadblock_correction`: start on-route, fill gaps, cut loops."""
        route = [r for r in dict.fromkeys(route_ids) if r in self.blocks]
        if not route:
            return route
        start, start_candidates = self._roadblock_candidates(rear_axle, route)
        if start not in route:
            path, found = self._bfs(route[0], start_candidates, 15, forward=False)
            if found:
                route[:0] = path[:-1]
            else:
                path, found = self._bfs(start, route[:3], 30, forward=True)
                if found:
                    end_idx = int(np.argmax(np.array(route) == path[-1]))
                    route = path + route[end_idx + 1 :]
        to_insert: dict[int, list[str]] = {}
        for i in range(len(route) - 1):
            if route[i] in self.blocks[route[i + 1]].incoming:
                continue
            path, found = self._bfs(route[i], [route[i + 1]], 30, forward=True)
            if found and path and len(path) >= 3:
                to_insert[i] = path[1:-1]
        offset = 1
        for i, path in to_insert.items():
            route[i + offset : i + offset] = path
            offset += len(path)
        return self._remove_loops(route)

    def _remove_loops(self, route: list[str]) -> list[str]:
        seen: list[shapely.Polygon] = []
        for idx, block_id in enumerate(route):
            if not self.blocks[block_id].connector:
                continue
            shape = self._block_polygons[block_id]
            if not seen:
                seen.append(shape)
                continue
            if idx and any(shapely.intersects(s, shape) and s.intersection(shape).area > 1 for s in seen):
                return route[:idx]
            seen.append(shape)
        return route

    # --- starting lane and centreline ------------------------------------------------------
    def starting_lane(self, ego_pose: np.ndarray, route_lanes: list[str], drivable: DrivableMap) -> str | None:
        """`_get_starting_lane`: the on-route lane under the rear axle with the least heading error."""
        point = shapely.Point(ego_pose[PoseIndex.X], ego_pose[PoseIndex.Y])
        route_set = set(route_lanes)
        candidates, errors = [], []
        for row in np.flatnonzero(np.isin(drivable.layers, LANE_LAYERS)):
            token = drivable.tokens[row]
            if token in route_set and drivable.polygons[row].intersects(point):
                baseline = self._baselines[token]
                distances = ((ego_pose[None, XY] - baseline[:, XY]) ** 2).sum(axis=-1) ** 0.5
                errors.append(
                    abs(
                        wrap_angle(baseline[int(np.argmin(distances)), PoseIndex.HEADING] - ego_pose[PoseIndex.HEADING])
                    )
                )
                candidates.append(token)
        if candidates:
            return candidates[int(np.argmin(np.abs(errors)))]
        corners = ego_corners(*(np.array(ego_pose[i]) for i in PoseIndex))
        center = shapely.Point(corners[BoxIndex.CENTER])
        footprint = shapely.Polygon(corners[BOX_CORNERS])
        best, best_distance = None, np.inf
        for lane_id in route_lanes:
            shape = self._lane_polygons[lane_id]
            if shape.contains(center):
                return lane_id
            distance = shape.distance(footprint)
            if distance < best_distance:
                best, best_distance = lane_id, distance
        return best

    def dijkstra(self, start_lane: str, route: list[str], route_lanes: list[str], depth: int = 30) -> list[str]:
        """`Dijkstra.search` to the last roadblock of the 30-block window ahead of the start lane."""
        start_block = self.lanes[start_lane].roadblock_id
        start_idx = int(np.argmax(np.array(route) == start_block)) if route else 0
        target = route[start_idx : start_idx + depth][-1]
        candidates = set(route_lanes)
        queue, frontier, dist, depths = [start_lane], [start_lane], [1.0], [1]
        parent: dict[str, str | None] = {start_lane: None}
        expanded, expanded_dist, expanded_depth = [], [], []
        end, found = start_lane, False
        while queue:
            best, idx = min((value, i) for i, value in enumerate(dist))
            current, current_depth = queue[idx], depths[idx]
            del dist[idx], queue[idx], frontier[idx], depths[idx]
            if self.lanes[current].roadblock_id == target:
                end, found = current, True
                break
            expanded.append(current), expanded_dist.append(best), expanded_depth.append(current_depth)
            for nxt in self.lanes[current].outgoing:
                if nxt not in candidates or nxt not in self.lanes:
                    continue
                alt = best + self._lengths[nxt]
                if nxt not in expanded and nxt not in frontier:
                    parent[nxt] = current
                    queue.append(nxt), frontier.append(nxt), dist.append(alt), depths.append(current_depth + 1)
                    end = nxt
                elif nxt in frontier:
                    j = frontier.index(nxt)
                    if alt < dist[j]:
                        parent[nxt], dist[j], depths[j] = current, alt, current_depth + 1
        if not found:
            deepest = max(expanded_depth)
            at_depth = [i for i, d in enumerate(expanded_depth) if d == deepest]
            _, j = min((expanded_dist[i], n) for n, i in enumerate(at_depth))
            end = expanded[at_depth[j]]
        path = [end]
        while parent[path[-1]] is not None:
            path.append(parent[path[-1]])
        return path[::-1]

    def centerline_states(self, lanes: list[str]) -> np.ndarray:
        return np.concatenate([self._baselines[lane] for lane in lanes], axis=0)
