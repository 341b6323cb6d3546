"""The synthetic generator of split version 1, kept verbatim for two tests: the frozen
scorer table was scored on its synthetic-val scenes, and its clairvoyant human is the negative
control of the causality tests. Not a data source: `navplan.data.synthetic` makes version 2.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
import shapely

from navplan.core.object_spec import UnknownNameError
from navplan.data.constants import CATEGORIES, EGO_FRONT_LENGTH, EGO_HALF_WIDTH
from navplan.data.geometry import absolute_to_relative, box_corners, ego_corners, wrap_angle
from navplan.data.road_builder import MapBuilder, arc_path, offset
from navplan.data.scene import MapData, Scene

TAGS = (
    "simple_lane_keep",
    "intersection_semantic",
    "curve_merge_ramp",
    "workzone_cone",
    "narrow_unclear_boundary",
    "occlusion_dense_clutter",
)
SPLIT_VERSION = 1
"""What the generator makes of a split: bumped whenever a split's scenes change, so stores, runs and
benchmarks of the old scenes are told apart from the new (their fingerprints carry it)."""


class UnknownSplitError(UnknownNameError):
    """A split name the generator does not know."""


SPLITS = {  # name: (seed, number of scenes)
    "synthetic-train": (1001, 1200),
    "synthetic-val": (2002, 240),
    "synthetic-test": (3003, 1200),
    "synthetic-mini": (4004, 36),
    "synthetic-rl": (5005, 4800),  # RL's scenes: ones the IL planner never imitated (its human futures unused)
}
DT = 0.1
STEPS = 50  # 5 s at 10 Hz
KEY_TIMES = np.arange(11) * 0.5
SIZES = {
    "vehicle": (4.8, 2.0, 1.6),
    "pedestrian": (0.6, 0.6, 1.7),
    "bicycle": (1.8, 0.7, 1.5),
    "traffic_cone": (0.4, 0.4, 0.7),
    "barrier": (1.5, 0.5, 1.0),
}


@dataclass
class Actor:
    kind: str
    path: np.ndarray  # [N, 3] poses at ~1 m (moving actors) or [1, 3] (static)
    progress: float = 0.0
    speed: float = 0.0
    desired: float = 0.0
    brake_at: float = np.inf  # s
    brake_decel: float = 0.0
    velocity_xy: tuple | None = None  # straight-line movers (pedestrians)
    start_time: float = 0.0


def _interp_path(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
    s = np.clip(s, 0.0, arc[-1])
    x = np.interp(s, arc, path[:, 0])
    y = np.interp(s, arc, path[:, 1])
    h = np.interp(s, arc, np.unwrap(path[:, 2]))
    return np.stack([x, y, h], axis=-1)


def _simulate_actors(actors: list[Actor]) -> np.ndarray:
    """Poses [A, 51, 3] at 10 Hz; vehicles on a shared path follow each other with IDM."""
    n = len(actors)
    poses = np.zeros((n, STEPS + 1, 3))
    progress = np.array([a.progress for a in actors], float)
    speed = np.array([a.speed for a in actors], float)
    path_ids = [id(a.path) for a in actors]
    for t in range(STEPS + 1):
        time = t * DT
        for i, a in enumerate(actors):
            if a.velocity_xy is not None:
                moving = max(0.0, time - a.start_time)
                poses[i, t] = [
                    a.path[0, 0] + a.velocity_xy[0] * moving,
                    a.path[0, 1] + a.velocity_xy[1] * moving,
                    a.path[0, 2],
                ]
            elif len(a.path) == 1:
                poses[i, t] = a.path[0]
            else:
                poses[i, t] = _interp_path(a.path, np.array([progress[i]]))[0]
        if t == STEPS:
            break
        accel = np.zeros(n)
        for i, a in enumerate(actors):
            if a.velocity_xy is not None or len(a.path) == 1:
                continue
            if time >= a.brake_at:
                accel[i] = -a.brake_decel if speed[i] > 0 else 0.0
                continue
            gap, lead_speed = 1e9, speed[i]
            for j in range(n):
                if j != i and path_ids[j] == path_ids[i] and progress[j] > progress[i]:
                    g = progress[j] - progress[i] - 5.0
                    if g < gap:
                        gap, lead_speed = g, speed[j]
            accel[i] = _idm(speed[i], a.desired, gap, speed[i] - lead_speed)
        speed = np.maximum(speed + accel * DT, 0.0)
        progress = progress + speed * DT
    return poses


def _idm(
    v: float,
    v0: float,
    gap: float,
    dv: float,
    a_max: float = 1.5,
    b: float = 2.0,
    s0: float = 2.0,
    headway: float = 1.5,
) -> float:
    s_star = s0 + max(0.0, v * headway + v * dv / (2 * np.sqrt(a_max * b)))
    free = 1 - (v / max(v0, 0.1)) ** 4
    return float(np.clip(a_max * (free - (s_star / max(gap, 0.1)) ** 2), -8.0, a_max))


def _drive_human(
    path: np.ndarray,
    v0: float,
    desired: float,
    obstacles: np.ndarray,
    half_widths: np.ndarray,
    half_lengths: np.ndarray,
    stop_at: float | None,
) -> np.ndarray:
    """The logged ego: IDM along `path`, yielding to obstacles [A, 51, 2] that will be in its way."""
    line = shapely.LineString(path[:, :2])
    s, v = 0.0, v0
    out = np.zeros((STEPS + 1, 3))
    n = len(obstacles)
    if n:
        pts = shapely.points(obstacles.reshape(-1, 2))
        along = shapely.line_locate_point(line, pts).reshape(n, STEPS + 1)
        lateral = shapely.distance(line, pts).reshape(n, STEPS + 1)
        in_way = lateral < (half_widths[:, None] + EGO_HALF_WIDTH + 0.8)
    for t in range(STEPS + 1):
        out[t] = _interp_path(path, np.array([s]))[0]
        if t == STEPS:
            break
        gap, lead_v = 1e9, v
        if n:
            horizon = min(STEPS, t + 35)
            for i in range(n):
                window = in_way[i, t : horizon + 1]
                if not window.any():
                    continue
                first = t + int(np.argmax(window))
                obj_s = along[i, first]
                g = obj_s - s - EGO_FRONT_LENGTH - half_lengths[i] - 1.0
                if obj_s > s - 1.0 and g < gap:
                    obj_v = (along[i, min(t + 1, STEPS)] - along[i, t]) / DT if first == t else 0.0
                    gap, lead_v = g, max(obj_v, 0.0)
        if stop_at is not None and stop_at > s:
            g = stop_at - s - EGO_FRONT_LENGTH
            if g < gap:
                gap, lead_v = g, 0.0
        a = _idm(v, desired, max(gap, 0.1), v - lead_v, a_max=1.2, b=3.0, s0=3.0, headway=2.0)
        v = max(v + a * DT, 0.0)
        s = s + v * DT
    return out


def _rng(split_seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([split_seed, index])


def _lane_path(builder_ids: list[list[str]], lane: int, lanes: dict) -> np.ndarray:
    points = np.concatenate([lanes[block[lane]]["centerline"] for block in builder_ids])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6])
    points = points[keep]
    heading = np.arctan2(np.gradient(points[:, 1]), np.gradient(points[:, 0]))
    return np.column_stack([points, heading])


def _road_scene(rng: np.random.Generator, tag: str):
    """Straight / curved multi-lane roads and their traffic."""
    builder = MapBuilder()
    lane_width = 3.5
    n_forward, n_backward, shoulder, curvature, wiggle, closed = 2, 1, 0.5, 0.0, None, None
    speed_limit = float(rng.choice([11.2, 13.4, 15.6]))
    if tag == "simple_lane_keep":
        n_forward, n_backward = int(rng.integers(1, 4)), int(rng.integers(0, 3))
        curvature = float(rng.uniform(-1 / 1500, 1 / 1500))
    elif tag == "curve_merge_ramp":
        n_forward, n_backward = int(rng.integers(2, 4)), int(rng.integers(0, 2))
        curvature = float(rng.choice([-1, 1]) * rng.uniform(1 / 220, 1 / 90))
        speed_limit = float(rng.uniform(10.0, 13.4))
    elif tag == "workzone_cone":
        n_forward, n_backward = int(rng.integers(2, 4)), int(rng.integers(0, 2))
        curvature = float(rng.uniform(-1 / 800, 1 / 800))
    elif tag == "narrow_unclear_boundary":
        lane_width = float(rng.uniform(2.7, 3.0))
        n_forward, n_backward, shoulder = 1, 1, 0.0
        curvature = float(rng.uniform(-1 / 400, 1 / 400))
        speed_limit = float(rng.uniform(8.0, 11.2))
    elif tag == "occlusion_dense_clutter":
        n_forward, n_backward, shoulder = 2, 1, 3.0
        speed_limit = float(rng.uniform(8.0, 11.2))
    ego_lane = int(rng.integers(0, n_forward))
    if tag == "workzone_cone":
        closed_lane = ego_lane + 1 if ego_lane + 1 < n_forward else ego_lane - 1
        start = 60 + float(rng.uniform(12, 30))
        closed = (closed_lane, start, start + float(rng.uniform(25, 45)))
    axis = arc_path(np.array([0.0, 0.0]), 0.0, 220.0, curvature)
    if tag == "narrow_unclear_boundary":
        wiggle = np.abs(np.convolve(rng.normal(0, 0.25, len(axis) + 10), np.ones(11) / 11, mode="same")[5:-5])
    fwd, bwd = builder.road("R", axis, lane_width, n_forward, n_backward, 50.0, speed_limit, shoulder, closed, wiggle)
    lanes = {lane["id"]: lane for lane in builder.lanes}
    ego_path = _lane_path(fwd, ego_lane, lanes)
    ego_s0 = 60.0
    actors: list[Actor] = []
    lane_paths = [_lane_path(fwd, i, lanes) for i in range(n_forward)]
    back_paths = [_lane_path(bwd, i, lanes) for i in range(n_backward)]
    v_ego = float(rng.uniform(0.75, 1.0) * speed_limit)
    tags = [tag]

    def vehicle(path, s, v, desired=None, **kw):
        actors.append(Actor("vehicle", path, s, v, v if desired is None else desired, **kw))

    if tag in ("simple_lane_keep", "curve_merge_ramp", "narrow_unclear_boundary", "workzone_cone"):
        stopped_gap = float(rng.uniform(45, 70)) if rng.random() < 0.25 else None
        if stopped_gap is not None:
            vehicle(lane_paths[ego_lane], ego_s0 + stopped_gap, 0.0, desired=0.0)
            tags.append("stopped_vehicle")
        if rng.random() < 0.7:
            gap = float(rng.uniform(14, 40 if stopped_gap is None else stopped_gap - 15))
            v_lead = float(rng.uniform(0.4, 1.0) * v_ego)
            if rng.random() < 0.4:
                vehicle(
                    lane_paths[ego_lane],
                    ego_s0 + gap,
                    v_lead,
                    brake_at=float(rng.uniform(0.5, 2.0)),
                    brake_decel=float(rng.uniform(2.0, 5.0)),
                )
                tags.append("lead_braking")
            else:
                vehicle(lane_paths[ego_lane], ego_s0 + gap, v_lead)
                tags.append("lead_vehicle")
        for i in range(n_forward):
            if i != ego_lane and rng.random() < 0.7 and not (closed and closed[0] == i):
                vehicle(lane_paths[i], ego_s0 + float(rng.uniform(-15, 40)), float(rng.uniform(0.6, 1.0) * speed_limit))
                tags.append("adjacent_traffic")
        for i in range(n_backward):
            if rng.random() < 0.7:
                vehicle(back_paths[i], float(rng.uniform(40, 140)), float(rng.uniform(0.6, 1.0) * speed_limit))
                tags.append("oncoming")
        if rng.random() < 0.3:
            edge = offset(lane_paths[n_forward - 1], -lane_width / 2 + 0.6)
            path = np.column_stack([edge, lane_paths[n_forward - 1][:, 2]])
            actors.append(Actor("bicycle", path, ego_s0 + float(rng.uniform(10, 40)), 4.5, 4.5))
            tags.append("cyclist")
        if tag == "curve_merge_ramp" and n_forward > 1:
            other = ego_lane + 1 if ego_lane + 1 < n_forward else ego_lane - 1
            s_m = ego_s0 + float(rng.uniform(15, 35))
            blend = np.clip((np.arange(len(ego_path)) - s_m) / 20.0, 0, 1)
            blend = blend * blend * (3 - 2 * blend)
            n_pts = min(len(lane_paths[other]), len(lane_paths[ego_lane]))
            pts = (
                lane_paths[other][:n_pts, :2] * (1 - blend[:n_pts, None])
                + lane_paths[ego_lane][:n_pts, :2] * blend[:n_pts, None]
            )
            heading = np.arctan2(np.gradient(pts[:, 1]), np.gradient(pts[:, 0]))
            vehicle(np.column_stack([pts, heading]), s_m - 5, float(rng.uniform(0.6, 0.9) * v_ego))
            tags.append("merging_vehicle")
    if tag == "workzone_cone":
        lane, s0, s1 = closed
        cone_path = lane_paths[lane]
        for s in np.arange(s0, s1, float(rng.uniform(3, 6))):
            pose = _interp_path(cone_path, np.array([s]))[0]
            side = offset(pose[None], float(rng.uniform(-1.0, 1.0)))[0]
            actors.append(Actor("traffic_cone", np.array([[side[0], side[1], pose[2]]])))
        if rng.random() < 0.5:
            pose = _interp_path(cone_path, np.array([s0 + 2]))[0]
            actors.append(Actor("barrier", pose[None]))
    if tag == "occlusion_dense_clutter":
        park = offset(ego_path, -(n_forward - ego_lane - 0.5) * lane_width - 1.5)
        spots = np.sort(rng.choice(np.arange(45, 160, 6.5), size=int(rng.integers(8, 15)), replace=False))
        for s in spots:
            i = int(min(s, len(park) - 1))
            actors.append(Actor("vehicle", np.array([[park[i, 0], park[i, 1], ego_path[i, 2]]])))
        s_ped = float(rng.uniform(18, 35)) + ego_s0
        i = int(s_ped)
        start = offset(ego_path[i : i + 1], -(n_forward - ego_lane - 0.5) * lane_width - 1.2)[0]
        direction = ego_path[i, 2] + np.pi / 2
        v_ped = float(rng.uniform(1.0, 1.6))
        actors.append(
            Actor(
                "pedestrian",
                np.array([[start[0], start[1], direction]]),
                velocity_xy=(v_ped * np.cos(direction), v_ped * np.sin(direction)),
                start_time=float(rng.uniform(0.0, 1.5)),
            )
        )
        if rng.random() < 0.6:
            vehicle(lane_paths[ego_lane], ego_s0 + float(rng.uniform(20, 45)), float(rng.uniform(0.5, 0.9) * v_ego))
        tags += ["parked_vehicles", "pedestrian_crossing"]
    if tag in ("simple_lane_keep", "narrow_unclear_boundary") and rng.random() < 0.25:
        s_ped = ego_s0 + float(rng.uniform(25, 50))
        i = int(s_ped)
        direction = ego_path[i, 2] + np.pi / 2
        start = offset(ego_path[i : i + 1], -(n_forward - ego_lane) * lane_width - 1.0)[0]
        v_ped = float(rng.uniform(1.0, 1.6))
        actors.append(
            Actor(
                "pedestrian",
                np.array([[start[0], start[1], direction]]),
                velocity_xy=(v_ped * np.cos(direction), v_ped * np.sin(direction)),
            )
        )
        tags.append("pedestrian_crossing")
    route = [block[0].rsplit("_", 1)[0] for block in fwd]
    return builder, ego_path, ego_s0, v_ego, speed_limit, actors, route, 1, [], None, tags


def _intersection_scene(rng: np.random.Generator):
    """A four-way junction: approach from the west, route left / straight / right, a light."""
    builder = MapBuilder()
    w = 3.5
    n = int(rng.integers(1, 3))
    speed_limit = float(rng.uniform(9.0, 13.4))
    half = n * w + 1.0
    # approach (west, heading east), exits east / north / south; each road two-way
    approach = arc_path(np.array([-130.0, 0.0]), 0.0, 130.0 - half, 0.0)
    east = arc_path(np.array([half, 0.0]), 0.0, 120.0, 0.0)
    north = arc_path(np.array([0.0, half]), np.pi / 2, 120.0, 0.0)
    south = arc_path(np.array([0.0, -half]), -np.pi / 2, 120.0, 0.0)
    fa, ba = builder.road("W", approach, w, n, n, 40.0, speed_limit)
    fe, be = builder.road("E", east, w, n, n, 40.0, speed_limit)
    fn, bn = builder.road("N", north, w, n, n, 40.0, speed_limit)
    fs, bs = builder.road("S", south, w, n, n, 40.0, speed_limit)
    lanes = {lane["id"]: lane for lane in builder.lanes}
    square = shapely.box(-half, -half, half, half)
    movement = int(rng.integers(0, 3))  # 0 left, 1 straight, 2 right
    exits = {0: fn, 1: fe, 2: fs}
    names = {0: "left", 1: "straight", 2: "right"}
    red = bool(rng.random() < 0.5)
    lights = []
    ego_lane = n - 1 if movement == 2 else 0
    for m in range(3):
        for lane in range(n):
            src = lanes[fa[-1][lane]]["centerline"]
            dst_lane = lane if m == 1 else (0 if m == 0 else n - 1)
            dst = lanes[exits[m][0][dst_lane]]["centerline"]
            start = np.array([src[-1, 0], src[-1, 1], 0.0])
            d = dst[1] - dst[0]
            end = np.array([dst[0, 0], dst[0, 1], np.arctan2(d[1], d[0])])
            cid = f"C{m}_{lane}"
            builder.connector(cid, f"X{m}", start, end, w, speed_limit)
            builder.link(fa[-1][lane], cid)
            builder.link(cid, exits[m][0][dst_lane])
            lights.append((cid, red))
    lanes = {lane["id"]: lane for lane in builder.lanes}
    union = square
    for lane in builder.lanes:
        if lane["connector"]:
            union = union.union(shapely.Polygon(lane["polygon"]))
    builder.intersections.append(np.asarray(shapely.Polygon(union.exterior.coords).exterior.coords))
    conn = f"C{movement}_{ego_lane}"
    dst_lane = ego_lane if movement == 1 else (0 if movement == 0 else n - 1)
    exit_ids = exits[movement]
    points = np.concatenate(
        [
            np.concatenate([lanes[b[ego_lane]]["centerline"] for b in fa]),
            lanes[conn]["centerline"],
            np.concatenate([lanes[b[dst_lane]]["centerline"] for b in exit_ids]),
        ]
    )
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6])
    points = points[keep]
    ego_path = np.column_stack([points, np.arctan2(np.gradient(points[:, 1]), np.gradient(points[:, 0]))])
    v_ego = float(rng.uniform(0.5, 0.95) * speed_limit)
    dist_to_line = float(rng.uniform(v_ego**2 / 5.0 + 10.0, 50.0))
    ego_s0 = (130.0 - half) - dist_to_line
    actors: list[Actor] = []
    tags = ["intersection_semantic", f"turn_{names[movement]}", "light_red" if red else "light_green"]
    cross = arc_path(np.array([-w / 2 - (n - 1) * w, 120.0]), -np.pi / 2, 240.0, 0.0)
    if red:
        for k in range(int(rng.integers(1, 3))):
            actors.append(
                Actor("vehicle", cross, float(rng.uniform(90, 125)) - 20 * k, float(rng.uniform(6, 10)), speed_limit)
            )
        tags.append("cross_traffic")
    if rng.random() < 0.5:
        path = _lane_path(ba, 0, lanes)
        actors.append(Actor("vehicle", path, float(rng.uniform(20, 60)), float(rng.uniform(4, 9)), speed_limit))
        tags.append("oncoming")
    if rng.random() < 0.4 and not red:
        actors.append(Actor("vehicle", ego_path, ego_s0 + float(rng.uniform(12, 25)), v_ego * 0.8, speed_limit))
        tags.append("lead_vehicle")
    stop_at = (130.0 - half) - 2.5 if red else None
    route = [b[0].rsplit("_", 1)[0] for b in fa] + [f"X{movement}"] + [b[0].rsplit("_", 1)[0] for b in exit_ids]
    return builder, ego_path, ego_s0, v_ego, speed_limit, actors, route, movement, lights, stop_at, tags


def _occlusion(centers: np.ndarray, corners: np.ndarray, ego_xy: np.ndarray) -> np.ndarray:
    """An agent is hidden when the sight line from the ego centre to it crosses another box."""
    boxes = shapely.polygons(corners)
    hidden = np.zeros(len(centers), bool)
    for i, c in enumerate(centers):
        line = shapely.LineString([ego_xy, c])
        hits = shapely.intersects(boxes, line)
        hits[i] = False
        hidden[i] = bool(hits.any())
    return hidden


def generate_scene(split: str, index: int) -> Scene:
    """Scene `index` of a split; the same arguments always give the same scene."""
    if split not in SPLITS:
        raise UnknownSplitError(f"unknown split {split!r}; known: {sorted(SPLITS)}")
    seed, size = SPLITS[split]
    if not 0 <= index < size:
        raise IndexError(f"{split} has {size} scenes; index {index} is out of range")
    rng = _rng(seed, index)
    tag = _tag_schedule(seed, size)[index]
    if tag == "intersection_semantic":
        builder, path, s0, v0, limit, actors, route, command, lights, stop_at, tags = _intersection_scene(rng)
    else:
        builder, path, s0, v0, limit, actors, route, command, lights, stop_at, tags = _road_scene(rng, tag)
        stop_at = None
    poses = _simulate_actors(actors)  # [A, 51, 3]
    kinds = [a.kind for a in actors]
    sizes = np.array([SIZES[k] for k in kinds]).reshape(-1, 3)
    half_w = sizes[:, 1] / 2 if len(kinds) else np.zeros(0)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
    ahead = arc >= s0 - 1e-9
    drive_path = np.concatenate([_interp_path(path, np.array([s0])), path[ahead][1:]])
    half_l = sizes[:, 0] / 2 if len(kinds) else np.zeros(0)
    human = _drive_human(
        drive_path, v0, limit, poses[:, :, :2], half_w, half_l, None if stop_at is None else stop_at - s0
    )
    history_s = s0 - v0 * np.array([1.5, 1.0, 0.5])
    history = _interp_path(path, history_s)
    keys = np.arange(0, STEPS + 1, 5)
    velocity = np.gradient(poses[:, :, :2], DT, axis=1) if len(kinds) else np.zeros((0, STEPS + 1, 2))
    static = np.isin(kinds, ["traffic_cone", "barrier"]) | np.array(
        [len(a.path) == 1 and a.velocity_xy is None for a in actors], bool
    )
    velocity[static] = 0.0

    theta = float(rng.uniform(-np.pi, np.pi))
    shift = rng.uniform(-2000, 2000, size=2)

    def tf_xy(xy):
        c, s = np.cos(theta), np.sin(theta)
        return np.stack(
            [c * xy[..., 0] - s * xy[..., 1] + shift[0], s * xy[..., 0] + c * xy[..., 1] + shift[1]], axis=-1
        )

    def tf_pose(p):
        out = p.copy()
        out[..., :2] = tf_xy(p[..., :2])
        out[..., 2] = wrap_angle(p[..., 2] + theta)
        return out

    ego_now = tf_pose(human[0])
    ego_hist = tf_pose(history)
    ego_states = np.zeros((4, 7))
    ego_states[:3, :3] = ego_hist
    ego_states[3, :3] = ego_now
    ego_states[:, 3] = v0
    human_rel = absolute_to_relative(ego_now, tf_pose(human[5::5]))
    agent_poses = tf_pose(poses[:, keys]) if len(kinds) else np.zeros((0, 11, 3))
    c, s = np.cos(theta), np.sin(theta)
    vel = velocity[:, keys]
    agent_vel = (
        np.stack([c * vel[..., 0] - s * vel[..., 1], s * vel[..., 0] + c * vel[..., 1]], axis=-1)
        if len(kinds)
        else np.zeros((0, 11, 2))
    )
    map_data = _transform_map(builder.build(), tf_xy)
    corners0 = (
        box_corners(
            agent_poses[:, 0, 0],
            agent_poses[:, 0, 1],
            np.cos(agent_poses[:, 0, 2]),
            np.sin(agent_poses[:, 0, 2]),
            sizes[:, 0] / 2,
            sizes[:, 1] / 2,
        )[:, :4]
        if len(kinds)
        else np.zeros((0, 4, 2))
    )
    ego_center = ego_corners(np.array(ego_now[0]), np.array(ego_now[1]), np.array(ego_now[2]))[4]
    occluded = _occlusion(agent_poses[:, 0, :2], corners0, ego_center) if len(kinds) else np.zeros(0, bool)
    if occluded.any():
        tags.append("occluded_agents")
    n_lights = len(lights)
    scene = Scene(
        token=f"{split}-{index:05d}",
        log_name=f"{split}-log{index // 12:04d}",
        map_name="synthetic",
        source="synthetic",
        timestamp_us=10_000_000,
        ego_times=np.array([-1.5, -1.0, -0.5, 0.0]),
        ego_states=ego_states,
        agent_ids=tuple(f"{kind}_{i}" for i, kind in enumerate(kinds)),
        agent_categories=np.array([CATEGORIES.index(k) for k in kinds], dtype=np.int64),
        agent_sizes=sizes,
        agent_times=KEY_TIMES.copy(),
        agent_poses=agent_poses,
        agent_velocities=agent_vel,
        agent_valid=np.ones((len(kinds), 11), bool),
        map=map_data,
        route_roadblock_ids=tuple(route),
        traffic_light_ids=tuple(cid for cid, _ in lights),
        traffic_light_red=np.array([[red] * 11 for _, red in lights], bool).reshape(n_lights, 11),
        agent_occluded=occluded,
        human_future=human_rel,
        previous_ego=ego_states[2].copy(),
        driving_command=int(command),
        tags=tuple(dict.fromkeys(tags)),
    )
    return scene.validate()


def _transform_map(data: MapData, tf) -> MapData:
    lanes = tuple(replace(lane, polygon=tf(lane.polygon), centerline=tf(lane.centerline)) for lane in data.lanes)
    blocks = tuple(replace(block, polygon=tf(block.polygon)) for block in data.roadblocks)
    areas = tuple(replace(area, polygon=tf(area.polygon)) for area in data.intersections)
    return MapData(lanes, blocks, areas, ())


@lru_cache(maxsize=8)
def _tag_schedule(seed: int, size: int) -> tuple[str, ...]:
    """Equal shares of the six tags, shuffled by the split seed."""
    order = np.resize(np.arange(len(TAGS)), size)
    np.random.default_rng(seed).shuffle(order)
    return tuple(TAGS[i] for i in order)


def split_size(split: str) -> int:
    if split not in SPLITS:
        raise UnknownSplitError(f"unknown split {split!r}; known: {sorted(SPLITS)}")
    return SPLITS[split][1]


def generate_split(split: str, limit: int | None = None) -> list[Scene]:
    size = split_size(split)
    return [generate_scene(split, i) for i in range(size if limit is None else min(limit, size))]
