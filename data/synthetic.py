"""Procedural scenes: the embedded default data set, seeded and deterministic.

Six scenario families, one per tag the paper's taxonomy uses (simple_lane_keep,
intersection_semantic, curve_merge_ramp, workzone_cone, narrow_unclear_boundary,
occlusion_dense_clutter), drawn in equal shares. Traffic follows its lanes with IDM (leaders
brake, queues form, pedestrians cross, cones close lanes), simulated from 2.5 s before the frame so
every agent has a 2 Hz history. The logged human future comes from `causal_human`: a careful IDM
driver that reacts, after a reaction time, to what it could see, never to an agent's future, and
never looks at the scorer. Every hazard it avoids shows itself in the frame's history (a leader
already braking, a pedestrian already walking toward the lane, a merging car already drifting),
except in scenes tagged `unforeseeable` (under a tenth), where the surprise is real for the human
too. Every scene sits under a random rigid transform so no heading is special.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache

import numpy as np
import shapely

from navplan.core.object_spec import UnknownNameError
from navplan.data.causal_human import (
    DT,
    STEPS,
    ArcPath,
    Human,
    World,
    eye_of,
    frame_only_world,
    hidden_from,
    idm,
    interp_path,
    occluder_corners,
)
from navplan.data.constants import CATEGORIES
from navplan.data.geometry import absolute_to_relative, wrap_angle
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
SPLIT_VERSION = 2
"""What the generator makes of a split: bumped whenever a split's scenes change, so stores, runs and
benchmarks of the old scenes are told apart from the new (their fingerprints carry it).
2: the causal human, agent history, foreseeable hazards, curb fillets at intersections."""


class UnknownSplitError(UnknownNameError):
    """A split name the generator does not know."""


class SplitVersionError(ValueError):
    """Something built from another version of the synthetic splits; the message names it."""


def check_split_version(metadata: dict, where: str) -> None:
    """Refuse what was built from synthetic scenes of another SPLIT_VERSION (a store's metadata, a
    run's fingerprint): its scenes are not the ones this generator makes under the same names."""
    fingerprint = metadata.get("fingerprint", {}) if isinstance(metadata, dict) else {}
    # build-store writes the source under fingerprint.inputs.scenes, older stores under fingerprint.scenes:
    # any synthetic split named anywhere in it (also inside a limited or concatenated source) is checked
    for part in _synthetic_parts(fingerprint):
        version = part.get("split_version", 1)
        if version != SPLIT_VERSION:
            raise SplitVersionError(
                f"{where}: built from {part.get('split')} of synthetic split version {version}; this generator "
                f"makes version {SPLIT_VERSION} under that name: rebuild it (navplan build-store)"
            )


def _synthetic_parts(fingerprint) -> list[dict]:
    if isinstance(fingerprint, dict):
        if fingerprint.get("kind") == "synthetic":
            return [fingerprint]
        return [p for value in fingerprint.values() for p in _synthetic_parts(value)]
    if isinstance(fingerprint, list):
        return [p for value in fingerprint for p in _synthetic_parts(value)]
    return []


SPLITS = {  # name: (seed, number of scenes)
    "synthetic-train": (1001, 1200),
    "synthetic-val": (2002, 240),
    "synthetic-test": (3003, 1200),
    "synthetic-mini": (4004, 36),
    "synthetic-rl": (5005, 4800),  # RL's scenes: ones the IL planner never imitated (its human futures unused)
}
PAST_S = 2.5  # the world is simulated from here: the 2 s of agent history and a margin before it
PAST_STEPS = round(PAST_S / DT)
KEY_TIMES = np.arange(11) * 0.5
HISTORY_TIMES = np.array([-2.0, -1.5, -1.0, -0.5])  # agent keyframes before the frame (2 Hz)
REACTION_STEPS = (5, 10)  # the human's reaction time, 0.5 ... 1.0 s, drawn per scene
CURB_FILLET_M = 6.0
UNFORESEEABLE = {"occlusion_dense_clutter": 0.25, "lead_braking": 0.12}  # share of those scenes made surprises
SIZES = {
    "vehicle": (4.8, 2.0, 1.6),
    "pedestrian": (0.6, 0.6, 1.7),
    "bicycle": (1.8, 0.7, 1.5),
    "traffic_cone": (0.4, 0.4, 0.7),
    "barrier": (1.5, 0.5, 1.0),
}


@dataclass
class Actor:
    """An agent as drawn: `progress` and `speed` are its state at t = 0 (the simulation starts it
    earlier, where it must have been); `brake_at` < 0 means it was already braking at the frame."""

    kind: str
    path: np.ndarray  # [N, 3] poses at ~1 m (moving actors) or [1, 3] (static)
    progress: float = 0.0
    speed: float = 0.0
    desired: float = 0.0
    brake_at: float = np.inf  # s
    brake_decel: float = 0.0
    velocity_xy: tuple | None = None  # straight-line movers (pedestrians)
    start_time: float = 0.0

    @property
    def static(self) -> bool:
        return self.velocity_xy is None and len(self.path) == 1


def _start_state(actor: Actor) -> tuple[float, float]:
    """Progress and speed at t = -PAST_S that bring the actor to its drawn state at t = 0."""
    braking = min(max(-actor.brake_at, 0.0), PAST_S)
    start_speed = actor.speed + actor.brake_decel * braking
    travelled = start_speed * (PAST_S - braking) + 0.5 * (start_speed + actor.speed) * braking
    return max(actor.progress - travelled, 0.0), start_speed


def _simulate_actors(actors: list[Actor], future_steps: int = STEPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses [A, S, 3], velocities [A, S, 2] and the last applied acceleration [A, S] at 10 Hz from
    t = -PAST_S to `future_steps` / 10 s; vehicles on a shared path follow each other with IDM (each
    step depends only on the ones before it, so a longer world starts as a shorter one)."""
    n, samples = len(actors), PAST_STEPS + future_steps + 1
    poses, velocity, applied = np.zeros((n, samples, 3)), np.zeros((n, samples, 2)), np.zeros((n, samples))
    starts = [_start_state(a) for a in actors]
    progress = np.array([p for p, _ in starts], float)
    speed = np.array([v for _, v in starts], float)
    desired = np.array(
        [max(a.desired, v) if a.brake_at < 0 else a.desired for a, (_, v) in zip(actors, starts, strict=True)]
    )
    path_ids = [id(a.path) for a in actors]
    tracks = {i: ArcPath.of(a.path) for i, a in enumerate(actors) if a.velocity_xy is None and not a.static}
    accel = np.zeros(n)
    for t in range(samples):
        time = (t - PAST_STEPS) * DT
        for i, a in enumerate(actors):
            if a.velocity_xy is not None:
                moving = max(0.0, time - a.start_time)
                poses[i, t] = [
                    a.path[0, 0] + a.velocity_xy[0] * moving,
                    a.path[0, 1] + a.velocity_xy[1] * moving,
                    a.path[0, 2],
                ]
                velocity[i, t] = a.velocity_xy if time >= a.start_time else (0.0, 0.0)
            elif a.static:
                poses[i, t] = a.path[0]
            else:
                poses[i, t] = tracks[i].at(np.array([progress[i]]))[0]
                velocity[i, t] = speed[i] * np.cos(poses[i, t, 2]), speed[i] * np.sin(poses[i, t, 2])
        applied[:, t] = accel
        if t == samples - 1:
            break
        accel = np.zeros(n)
        for i, a in enumerate(actors):
            if a.velocity_xy is not None or a.static:
                continue
            if time >= a.brake_at:
                accel[i] = -a.brake_decel if speed[i] > 0 else 0.0
                continue
            if desired[i] <= 0.0:  # a stopped vehicle stays stopped
                continue
            gap, lead_speed = 1e9, speed[i]
            for j in range(n):
                if j != i and path_ids[j] == path_ids[i] and progress[j] > progress[i]:
                    g = progress[j] - progress[i] - 5.0
                    if g < gap:
                        gap, lead_speed = g, speed[j]
            accel[i] = idm(speed[i], desired[i], gap, speed[i] - lead_speed)
        new_speed = np.maximum(speed + accel * DT, 0.0)
        accel = (new_speed - speed) / DT
        speed = new_speed
        progress = progress + speed * DT
    return poses, velocity, applied


def _rng(split_seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([split_seed, index])


def _lane_path(builder_ids: list[list[str]], lane: int, lanes: dict) -> np.ndarray:
    points = np.concatenate([lanes[block[lane]]["centerline"] for block in builder_ids])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6])
    points = points[keep]
    heading = np.arctan2(np.gradient(points[:, 1]), np.gradient(points[:, 0]))
    return np.column_stack([points, heading])


def _in_view(rng: np.random.Generator, speed: float) -> float:
    """How far ahead a foreseeable pedestrian is at the frame: far enough to stop for at ~3 m/s^2
    after a reaction time."""
    near = max(25.0, 2.5 * speed + 12.0)
    return float(rng.uniform(near, near + 20.0))


def _pedestrian(curb: np.ndarray, direction: float, speed: float, start_time: float) -> Actor:
    """A pedestrian at `curb` at t = 0, walking along `direction` from `start_time` (negative: it
    set off before the frame, from where it must have been)."""
    velocity = (speed * np.cos(direction), speed * np.sin(direction))
    walked = max(-start_time, 0.0)
    start = np.array([[curb[0] - velocity[0] * walked, curb[1] - velocity[1] * walked, direction]])
    return Actor("pedestrian", start, velocity_xy=velocity, start_time=start_time)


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
            # no log closes on a slower leader without room to ease off: a headway plus 2 s of the closing speed
            gap = max(gap, min(1.2 * v_ego + 2.0 * (v_ego - v_lead), 40.0 if stopped_gap is None else stopped_gap - 15))
            if rng.random() < 0.4:
                if rng.random() < UNFORESEEABLE["lead_braking"]:  # brakes after the frame, no cue in it
                    brake_at, decel = float(rng.uniform(0.5, 2.0)), float(rng.uniform(2.0, 5.0))
                    tags.append("unforeseeable")
                else:  # already braking in the history the frame shows, far enough ahead to ease off
                    brake_at, decel = float(rng.uniform(-1.6, -1.0)), float(rng.uniform(1.5, 3.0))
                    gap = max(gap, 28.0) if stopped_gap is None else max(gap, min(28.0, stopped_gap - 15))
                vehicle(lane_paths[ego_lane], ego_s0 + gap, v_lead, brake_at=brake_at, brake_decel=decel)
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
            s_car = ego_s0 + float(rng.uniform(18, 35))
            s_m = s_car - float(rng.uniform(2, 6))  # already drifting toward the ego lane at the frame
            n_pts = min(len(lane_paths[other]), len(lane_paths[ego_lane]))
            along = ArcPath.of(lane_paths[other][:n_pts]).arc  # the car's own arc length until it drifts
            blend = np.clip((along - s_m) / 20.0, 0, 1)
            blend = blend * blend * (3 - 2 * blend)
            pts = (
                lane_paths[other][:n_pts, :2] * (1 - blend[:n_pts, None])
                + lane_paths[ego_lane][:n_pts, :2] * blend[:n_pts, None]
            )
            heading = np.arctan2(np.gradient(pts[:, 1]), np.gradient(pts[:, 0]))
            vehicle(np.column_stack([pts, heading]), s_car, float(rng.uniform(0.6, 0.9) * v_ego))
            tags.append("merging_vehicle")
    if tag == "workzone_cone":
        lane, s0, s1 = closed
        cone_path = lane_paths[lane]
        for s in np.arange(s0, s1, float(rng.uniform(3, 6))):
            pose = interp_path(cone_path, np.array([s]))[0]
            side = offset(pose[None], float(rng.uniform(-1.0, 1.0)))[0]
            actors.append(Actor("traffic_cone", np.array([[side[0], side[1], pose[2]]])))
        if rng.random() < 0.5:
            pose = interp_path(cone_path, np.array([s0 + 2]))[0]
            actors.append(Actor("barrier", pose[None]))
    if tag == "occlusion_dense_clutter":
        park = offset(ego_path, -(n_forward - ego_lane - 0.5) * lane_width - 1.5)
        spots = np.sort(rng.choice(np.arange(45, 160, 6.5), size=int(rng.integers(8, 15)), replace=False))
        surprise = bool(rng.random() < UNFORESEEABLE["occlusion_dense_clutter"])
        s_ped = ego_s0 + float(rng.uniform(18, 35) if surprise else _in_view(rng, v_ego))
        if not surprise:  # a gap in the parked row wide enough for the sight line: the pedestrian is in plain view
            spots = spots[(spots < s_ped - 0.35 * (s_ped - ego_s0) - 4.0) | (spots > s_ped + 3.0)]
        for s in spots:
            i = int(min(s, len(park) - 1))
            actors.append(Actor("vehicle", np.array([[park[i, 0], park[i, 1], ego_path[i, 2]]])))
        i = int(s_ped)
        curb = offset(ego_path[i : i + 1], -(n_forward - ego_lane - 0.5) * lane_width - 1.2)[0]
        direction = ego_path[i, 2] + np.pi / 2
        v_ped = float(rng.uniform(1.0, 1.6))
        if surprise:  # steps out from between parked cars after the frame
            start_time = float(rng.uniform(0.3, 1.5))
            tags.append("unforeseeable")
        else:  # already walking toward the lane
            start_time = float(rng.uniform(-2.0, -0.8))
        actors.append(_pedestrian(curb, direction, v_ped, start_time))
        if rng.random() < 0.6:
            vehicle(lane_paths[ego_lane], ego_s0 + float(rng.uniform(20, 45)), float(rng.uniform(0.5, 0.9) * v_ego))
        tags += ["parked_vehicles", "pedestrian_crossing"]
    if tag in ("simple_lane_keep", "narrow_unclear_boundary") and rng.random() < 0.25:
        s_ped = ego_s0 + _in_view(rng, v_ego)
        i = int(s_ped)
        direction = ego_path[i, 2] + np.pi / 2
        curb = offset(ego_path[i : i + 1], -(n_forward - ego_lane) * lane_width - 1.0)[0]
        v_ped = float(rng.uniform(1.0, 1.6))
        actors.append(_pedestrian(curb, direction, v_ped, float(rng.uniform(-2.0, -0.8))))
        tags.append("pedestrian_crossing")
    route = [block[0].rsplit("_", 1)[0] for block in fwd]
    return builder, ego_path, ego_s0, v_ego, speed_limit, actors, route, 1, [], None, tags


def _curb_fillets(builder: MapBuilder, square: shapely.Polygon, radius: float) -> shapely.Geometry:
    """The rounded curbs where each road meets the junction square: the closing (grow, then shrink
    by `radius`) of square and roads fills their square inner corners, which a turning car's
    footprint would otherwise clip."""
    near = square.buffer(2 * radius, join_style="mitre")
    roads = shapely.union_all(
        [shapely.Polygon(b["polygon"]).intersection(near) for b in builder.blocks if not b["connector"]]
    )
    local = square.union(roads)
    closed = local.buffer(radius, join_style="round").buffer(-radius, join_style="round")
    return closed.difference(local).intersection(square.buffer(radius, join_style="mitre"))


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
    union = union.union(_curb_fillets(builder, square, CURB_FILLET_M))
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


@dataclass(frozen=True)
class _Draft:
    """A scene before the random rigid transform: its world, the human's inputs and the rest."""

    world: World
    path: np.ndarray  # the ego's route path [N, 3]
    s0: float  # its arc length at t = 0
    v0: float
    speed_limit: float
    reaction_steps: int
    stop_at: float | None  # a red light's stop line, arc length from s0
    kinds: tuple[str, ...]
    sizes: np.ndarray
    map_data: MapData
    route: tuple[str, ...]
    command: int
    lights: tuple
    red: bool
    tags: tuple[str, ...]
    theta: float
    shift: np.ndarray

    def to_global(self, poses: np.ndarray) -> np.ndarray:
        out = poses.copy()
        out[..., :2] = _rotate(poses[..., :2], self.theta) + self.shift
        out[..., 2] = wrap_angle(poses[..., 2] + self.theta)
        return out

    @cached_property
    def human(self) -> Human:
        """The scene's human, built once per draft."""
        return self.human_in(self.world)

    def human_in(self, world: World) -> Human:
        """The scene's human in `world`: this scene's world edited (an agent cut, hidden samples)."""
        return Human(self.path, self.s0, self.v0, self.speed_limit, world, self.reaction_steps, self.stop_at)


def _rotate(xy: np.ndarray, theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def _draft(split: str, index: int) -> _Draft:
    if split not in SPLITS:
        raise UnknownSplitError(f"unknown split {split!r}; known: {sorted(SPLITS)}")
    seed, size = SPLITS[split]
    if not 0 <= index < size:
        raise IndexError(f"{split} has {size} scenes; index {index} is out of range")
    return draft_of(seed, size, index)


@lru_cache(maxsize=4)
def draft_of(seed: int, size: int, index: int, future_steps: int = STEPS) -> _Draft:
    """Scene `index` of the split seeded `seed` (of `size` scenes) before it is cut into a frame, its
    world simulated `future_steps` / 10 s past the frame."""
    rng = _rng(seed, index)
    tag = _tag_schedule(seed, size)[index]
    if tag == "intersection_semantic":
        builder, path, s0, v0, limit, actors, route, command, lights, stop_at, tags = _intersection_scene(rng)
    else:
        builder, path, s0, v0, limit, actors, route, command, lights, stop_at, tags = _road_scene(rng, tag)
        stop_at = None
    poses, velocity, accel = _simulate_actors(actors, future_steps)
    kinds = tuple(a.kind for a in actors)
    sizes = np.array([SIZES[k] for k in kinds], float).reshape(-1, 3)
    world = World(
        xy=poses[..., :2],
        heading=poses[..., 2],
        velocity=velocity,
        accel=accel,
        present=np.ones(poses.shape[:2], bool),
        static=np.array([a.static for a in actors], bool),
        half_length=sizes[:, 0] / 2,
        half_width=sizes[:, 1] / 2,
        vehicle=np.array([k == "vehicle" for k in kinds], bool),
        past_steps=PAST_STEPS,
    )
    reaction = int(rng.integers(REACTION_STEPS[0], REACTION_STEPS[1] + 1))
    theta = float(rng.uniform(-np.pi, np.pi))
    shift = rng.uniform(-2000, 2000, size=2)
    return _Draft(
        world=world,
        path=path,
        s0=s0,
        v0=v0,
        speed_limit=limit,
        reaction_steps=reaction,
        stop_at=None if stop_at is None else stop_at - s0,
        kinds=kinds,
        sizes=sizes,
        map_data=_transform_map(builder.build(), lambda xy: _rotate(xy, theta) + shift),
        route=tuple(route),
        command=int(command),
        lights=tuple(cid for cid, _ in lights),
        red=bool(lights and lights[0][1]),
        tags=tuple(tags),
        theta=theta,
        shift=shift,
    )


def human_poses(split: str, index: int, cut: tuple[str, float] | None = None) -> np.ndarray:
    """The human's global rear-axle poses [51, 3] at t = 0 ... 5 s in scene `index` of `split`; with
    `cut = (track_id, t_s)` the agent `track_id` is removed from t_s on (its log replays until then)."""
    draft = _draft(split, index)
    human = draft.human
    if cut is not None:
        track_id, t_s = cut
        ids = _agent_ids(draft.kinds)
        if track_id not in ids:
            raise KeyError(f"cut: scene {split}-{index:05d} has no agent {track_id!r}; it has {list(ids)}")
        human = draft.human_in(draft.world.without(ids.index(track_id), cut_sample(t_s)))
    return draft.to_global(human.drive().poses)


def frame_only_human_poses(split: str, index: int) -> np.ndarray:
    """The human's own model driven from the t = 0 observation alone (`causal_human.frame_only_world`:
    the agents seen now, forecast from their history, never their logged future), global rear-axle
    poses [51, 3]: the best a planner that reads only the frame could do with this driver's rules.
    Where it falls short of the logged human is what no planner can win from the frame."""
    draft = _draft(split, index)
    now = draft.human.path.at(np.array([draft.s0]))[0]
    return draft.to_global(draft.human_in(frame_only_world(draft.world, now)).drive().poses)


def cut_sample(t_s: float) -> int:
    """The first world sample at or after t_s (the world starts at -PAST_S)."""
    return PAST_STEPS + max(math.ceil(t_s / DT - 1e-9), -PAST_STEPS)


def reaction_time_s(split: str, index: int) -> float:
    """The human's reaction time in that scene."""
    return _draft(split, index).reaction_steps * DT


def _agent_ids(kinds: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f"{kind}_{i}" for i, kind in enumerate(kinds))


def generate_scene(split: str, index: int) -> Scene:
    """Scene `index` of a split; the same arguments always give the same scene."""
    draft = _draft(split, index)
    human = draft.to_global(draft.human.drive().poses)
    ego_history = draft.to_global(interp_path(draft.path, draft.s0 - draft.v0 * np.array([1.5, 1.0, 0.5])))
    ego_states = np.zeros((4, 7))
    ego_states[:3, :3] = ego_history
    ego_states[3, :3] = human[0]
    ego_states[:, 3] = draft.v0
    return scene_at(
        draft,
        0,
        interp_path(draft.path, np.array([draft.s0]))[0],
        ego_states,
        human[5::5],
        token=f"{split}-{index:05d}",
        log_name=f"{split}-log{index // 12:04d}",
        previous_ego=ego_states[2].copy(),
    )


def scene_at(
    draft: _Draft,
    step: int,
    local_ego: np.ndarray,
    ego_states: np.ndarray,
    human_future: np.ndarray,
    token: str,
    log_name: str,
    previous_ego: np.ndarray | None,
    previous_token: str | None = None,
    frame_type: str = "original",
    timestamp_us: int = 10_000_000,
) -> Scene:
    """The frame `step` / 10 s after the draft's t = 0: the ego's rear-axle pose in the draft's own frame
    (`local_ego`, where sight lines start), its global states [4, 7] at -1.5 ... 0 s of the frame, the
    human's global future poses every 0.5 s; agents at its keyframes and 2 s before."""
    world, n = draft.world, len(draft.kinds)
    now = PAST_STEPS + step
    keys = now + np.arange(0, STEPS + 1, 5)
    past = now + np.round(HISTORY_TIMES / DT).astype(int)
    if past[0] < 0 or keys[-1] >= world.xy.shape[1]:
        raise ValueError(f"frame {step / 10:.1f} s after the draft's t = 0 lies outside its simulated world")
    poses = np.concatenate([world.xy, world.heading[..., None]], axis=-1)
    velocity = _rotate(world.velocity, draft.theta)
    corners, occluders = occluder_corners(world)
    ego_now = ego_states[-1]
    occluded = hidden_from(eye_of(local_ego), world.xy[:, now], corners, occluders)
    tags = list(draft.tags)
    if occluded.any():
        tags.append("occluded_agents")
    n_lights = len(draft.lights)
    scene = Scene(
        token=token,
        log_name=log_name,
        map_name="synthetic",
        source="synthetic",
        timestamp_us=timestamp_us,
        ego_times=np.array([-1.5, -1.0, -0.5, 0.0]),
        ego_states=ego_states,
        agent_ids=_agent_ids(draft.kinds),
        agent_categories=np.array([CATEGORIES.index(k) for k in draft.kinds], dtype=np.int64),
        agent_sizes=draft.sizes,
        agent_times=KEY_TIMES.copy(),
        agent_poses=draft.to_global(poses[:, keys]),
        agent_velocities=velocity[:, keys],
        agent_valid=np.ones((n, len(keys)), bool),
        agent_history_times=HISTORY_TIMES.copy(),
        agent_history_poses=draft.to_global(poses[:, past]),
        agent_history_velocities=velocity[:, past],
        agent_history_valid=np.ones((n, len(past)), bool),
        map=draft.map_data,
        route_roadblock_ids=draft.route,
        traffic_light_ids=draft.lights,
        traffic_light_red=np.full((n_lights, len(keys)), draft.red, bool),
        agent_occluded=occluded,
        human_future=absolute_to_relative(ego_now, human_future),
        previous_ego=previous_ego,
        previous_token=previous_token,
        driving_command=draft.command,
        tags=tuple(dict.fromkeys(tags)),
        frame_type=frame_type,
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
