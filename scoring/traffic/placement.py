"""Which vehicles NAVSIM v2.2's IDM policy drives, where it puts them at t = 0, and the path each
follows (`navsim_idm_agents_builder.build_idm_agents_on_map_rails`, nuPlan's `get_starting_segment`,
`IDMAgent`, `create_path_from_se2`), computed once per scene.

Quirks kept because NAVSIM's scores depend on them:
- a vehicle's path is the lane or connector it starts on, nothing beyond (a v2.2 metric cache has no
  traffic-light status, so the route planner never runs);
- the path drops the baseline's last vertex (`create_path_from_se2` zips states with their
  progress differences, one shorter);
- among the lanes holding the vehicle's centre, the one with the smallest raw (unwrapped) heading
  difference wins;
- a lane without a speed limit inherits the limit of the vehicle placed before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from navplan.data.constants import CATEGORIES
from navplan.data.geometry import box_corners, ego_corners
from navplan.data.scene import MapData, Scene, SceneError
from navplan.scoring.traffic.parameters import NAVSIM_IDM, IdmParameters

VEHICLE = CATEGORIES.index("vehicle")


@dataclass(frozen=True)
class LaneLayers:
    """A map's lanes as nuPlan's map API answers `is_in_layer` / `get_all_map_objects`: polygons
    that contain a point (boundary excluded), in the map's order."""

    lanes: tuple  # (id, polygon, baseline LineString, speed limit or None) of lanes (not connectors)
    connectors: tuple  # the same of lane connectors
    intersections: np.ndarray  # shapely polygons

    @classmethod
    def of(cls, map_data: MapData) -> LaneLayers:
        def entry(lane):
            return (lane.id, shapely.Polygon(lane.polygon), shapely.LineString(lane.centerline), lane.speed_limit_mps)

        usable = [lane for lane in map_data.lanes if len(lane.centerline) >= 2 and len(lane.polygon) >= 3]
        return cls(
            tuple(entry(lane) for lane in usable if not lane.connector),
            tuple(entry(lane) for lane in usable if lane.connector),
            np.array([shapely.Polygon(area.polygon) for area in map_data.intersections], dtype=object),
        )

    def in_lane(self, point) -> bool:
        return any(polygon.contains(point) for _, polygon, _, _ in self.lanes)

    def in_intersection(self, point) -> bool:
        return bool(len(self.intersections) and shapely.contains(self.intersections, point).any())

    def segments_at(self, point) -> tuple:
        """`get_starting_segment`'s candidates: lanes holding the point, else the connectors of an
        intersection holding it."""
        if self.in_lane(point):
            return tuple(s for s in self.lanes if s[1].contains(point))
        if self.in_intersection(point):
            return tuple(s for s in self.connectors if s[1].contains(point))
        return ()


def nearest_pose(line: shapely.LineString, point, chord: float) -> tuple[float, float, float, float]:
    """nuPlan's `NuPlanPolylineMapObject.get_nearest_pose_from_position` and its arc length:
    (x, y, heading, arc), the heading from a 0.5 m chord ahead (behind at the line's end)."""
    arc = line.project(point)
    here = line.interpolate(arc)
    ahead = line.interpolate(arc + chord)
    if here.equals(ahead):
        behind = line.interpolate(arc - chord)
        heading = np.arctan2(here.y - behind.y, here.x - behind.x)
    else:
        heading = np.arctan2(ahead.y - here.y, ahead.x - here.x)
    return here.x, here.y, float(heading), float(arc)


def starting_segment(layers: LaneLayers, x: float, y: float, heading: float, chord: float):
    """(segment, (x, y, heading, arc) on its baseline) or None (`get_starting_segment`)."""
    point = shapely.Point(x, y)
    segments = layers.segments_at(point)
    if not segments:
        return None
    poses = [nearest_pose(s[2], point, chord) for s in segments]
    best = int(np.argmin([abs(p[2] - heading) for p in poses]))
    return segments[best], poses[best]


def idm_path(line: shapely.LineString) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`create_path_from_se2(baseline_path.discrete_path)`: (xy [P, 2], unwrapped heading [P],
    progress [P]); each vertex carries its outgoing segment's heading, a vertex followed by one
    within 1e-8 m is dropped, and so is the last vertex."""
    xy = np.asarray(line.coords, dtype=np.float64)[:, :2]
    vectors = np.diff(xy, axis=0)
    headings = np.arctan2(vectors[:, 1], vectors[:, 0])
    headings = np.append(headings, headings[-1])
    progress = np.concatenate([[0.0], np.cumsum(np.linalg.norm(vectors, axis=1))])
    keep = ~np.isclose(np.diff(progress), 0.0)  # one shorter than the vertices: the last is never kept
    return xy[:-1][keep], np.unwrap(headings[:-1][keep]), progress[:-1][keep]


@dataclass(frozen=True)
class IdmScene:
    """The IDM vehicles of one scene (N, in update order) and the parked ones that may stay (F)."""

    rows: np.ndarray  # [N] the scene's agent rows
    half_length: np.ndarray  # [N]
    half_width: np.ndarray  # [N]
    progress: np.ndarray  # [N] arc length on the path at t = 0
    speed: np.ndarray  # [N] |v| at t = 0
    target_speed: np.ndarray  # [N]
    snapped_poses: np.ndarray  # [N, 3] the box centre moved onto the baseline: its occupancy until it first moves
    path_xy: np.ndarray  # [N, P, 2] padded
    path_heading: np.ndarray  # [N, P]
    path_progress: np.ndarray  # [N, P]
    path_points: np.ndarray  # [N] int64
    parked_rows: np.ndarray  # [F] vehicles kept at their t = 0 box while no IDM vehicle overlaps it
    parked_boxes: np.ndarray  # [F, 4, 2] their boxes in the current frame
    vehicle_rows: np.ndarray  # [V] every vehicle of the scene: the policy replaces them all from step 1

    def __len__(self) -> int:
        return len(self.rows)


def place_vehicles(
    scene: Scene, lane_map: MapData, ego: np.ndarray, boxes_now: np.ndarray, parameters: IdmParameters = NAVSIM_IDM
) -> IdmScene:
    """The scene's t = 0 vehicles placed on `lane_map`'s lanes as NAVSIM's builder places them around
    the ego (rear-axle pose [3]); `boxes_now` [A, 4, 2]: each agent's box in the current frame, where a
    parked vehicle stays. A lane path NAVSIM could not build is refused by name, as NAVSIM fails the scene."""
    layers = LaneLayers.of(lane_map)
    ego_box = shapely.Polygon(ego_corners(np.array(ego[0]), np.array(ego[1]), np.array(ego[2]))[:4])
    occupied = [ego_box]
    now = current_agents(scene)
    vehicles = np.flatnonzero(now & (scene.agent_categories == VEHICLE))
    placed: list[tuple] = []
    parked: list[tuple[int, np.ndarray]] = []
    target = parameters.target_velocity
    for row in vehicles:
        x, y, heading = scene.agent_poses[row, 0]
        half_length, half_width = scene.agent_sizes[row, 0] / 2, scene.agent_sizes[row, 1] / 2
        speed = float(np.hypot(*scene.agent_velocities[row, 0]))
        found = starting_segment(layers, x, y, heading, parameters.heading_chord)
        lateral = None if found is None else float(np.hypot(found[1][0] - x, found[1][1] - y))
        on_rails = found is not None and lateral <= parameters.snap_threshold
        box = None
        if on_rails:
            px, py, ph, _ = found[1]
            box = box_corners(px, py, np.cos(ph), np.sin(ph), half_length, half_width)[:4]
            shape = shapely.Polygon(box)
            on_rails = not any(shape.intersects(other) for other in occupied)
            if on_rails:
                occupied.append(shape)
        if not on_rails:
            point = shapely.Point(x, y)
            off_lanes = not (layers.in_lane(point) or layers.in_intersection(point))
            stationary = speed < parameters.stationary_speed
            if (stationary and off_lanes) or (lateral is not None and lateral > parameters.snap_threshold):
                parked.append((row, boxes_now[row]))
            continue
        (lane_id, _, line, limit), (_, _, _, arc) = found
        xy, headings, progress = idm_path(line)
        if len(progress) < 2:
            raise SceneError(
                f"scene {scene.token!r}: lane {lane_id!r} under vehicle {scene.agent_ids[row]!r} gives NAVSIM's IDM "
                "a path of fewer than 2 points (nuPlan's InterpolatedPath refuses it)"
            )
        target = limit or target  # NAVSIM's builder reassigns its argument: a missing limit inherits
        placed.append((row, half_length, half_width, arc, speed, target, found[1][:3], xy, headings, progress))
    return _pack(placed, parked, np.flatnonzero(scene.agent_categories == VEHICLE))


def current_agents(scene: Scene) -> np.ndarray:
    """[A] the agents of the log's current frame (a metric cache records them; else those seen at t = 0)."""
    inputs = scene.scoring_inputs
    if inputs is None:
        return scene.agent_valid[:, 0] if scene.num_agents else np.zeros(0, bool)
    if inputs.agent_now is None:
        raise SceneError(
            f"scene {scene.token!r}: a metric cache read or stored without its current frame "
            "(`current_tracked_objects`), which reactive traffic starts from; read the cache again or rebuild the store"
        )
    return inputs.agent_now


def _pack(placed: list[tuple], parked: list[tuple[int, np.ndarray]], vehicles: np.ndarray) -> IdmScene:
    n = len(placed)
    points = max([len(p[9]) for p in placed], default=2)
    path_xy, path_heading, path_progress = np.zeros((n, points, 2)), np.zeros((n, points)), np.zeros((n, points))
    for i, p in enumerate(placed):
        m = len(p[9])
        path_xy[i, :m], path_heading[i, :m], path_progress[i, :m] = p[7], p[8], p[9]

    def column(index: int) -> np.ndarray:
        return np.array([p[index] for p in placed], dtype=np.float64)

    return IdmScene(
        rows=np.array([p[0] for p in placed], dtype=np.int64),
        half_length=column(1),
        half_width=column(2),
        progress=column(3),
        speed=column(4),
        target_speed=column(5),
        snapped_poses=np.array([p[6] for p in placed], dtype=np.float64).reshape(n, 3),
        path_xy=path_xy,
        path_heading=path_heading,
        path_progress=path_progress,
        path_points=np.array([len(p[9]) for p in placed], dtype=np.int64),
        parked_rows=np.array([r for r, _ in parked], dtype=np.int64),
        parked_boxes=np.array([b for _, b in parked], dtype=np.float64).reshape(len(parked), 4, 2),
        vehicle_rows=vehicles.astype(np.int64),
    )
