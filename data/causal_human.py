"""The logged human of the synthetic scenes: a careful IDM driver that acts only on what it could see.

At each 0.1 s step it acts on what it perceived one reaction time earlier (0.5 to 1.0 s, drawn per
scene): the agents present then, within the observation's radius, in its line of sight past parked
and static objects, and among the nearest `count`, each with its pose, velocity and acceleration
at that instant. It forecasts each one along and across its own path (vehicles at constant
acceleration until they stop, everyone else at constant velocity) and yields to the first that will
be in its way within 3.5 s. It never reads an agent's future: removing an agent from t_s on leaves
its poses up to t_s + reaction time unchanged, and so does changing anything it did not perceive
(`tests/data/test_causal_human.py`). It keeps no memory between steps.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import shapely

from navplan.data.constants import (
    EGO_FRONT_LENGTH,
    EGO_HALF_WIDTH,
    OBSERVED_AGENT_RADIUS_M,
    OBSERVED_AGENTS,
    REAR_AXLE_TO_CENTER,
)

DT = 0.1
STEPS = 50  # the logged future: 5 s at 10 Hz
LOOKAHEAD_STEPS = 35  # how far ahead the human forecasts who will be in its way
CLEARANCE_M = 0.8  # lateral margin beyond both half-widths that still counts as in its way
CURVE_LATERAL = 2.0  # m/s^2: the lateral acceleration the human allows itself in a curve
CURVE_BRAKE = 1.5  # m/s^2: how gently it slows for a curve ahead
CURVE_LOOKAHEAD_M = 80.0
CURVE_WINDOW_M = 5.0


@dataclass(frozen=True)
class Perception:
    """What the human can see: by default the observation's agent radius and count."""

    radius_m: float = OBSERVED_AGENT_RADIUS_M
    count: int = OBSERVED_AGENTS


@dataclass(frozen=True)
class World:
    """The agents around the ego at 10 Hz from t = -past_steps * DT: arrays [A, S] per agent."""

    xy: np.ndarray  # [A, S, 2] box centres
    heading: np.ndarray  # [A, S]
    velocity: np.ndarray  # [A, S, 2] global, the agent's velocity at that instant
    accel: np.ndarray  # [A, S] along its heading, the last acceleration it applied
    present: np.ndarray  # [A, S] bool: the agent exists (a cut removes it from then on)
    static: np.ndarray  # [A] bool: parked vehicles, cones and barriers, the only occluders
    half_length: np.ndarray  # [A]
    half_width: np.ndarray  # [A]
    vehicle: np.ndarray  # [A] bool: forecast at constant acceleration
    past_steps: int

    def without(self, agent: int, from_sample: int) -> World:
        """The same world with `agent` gone from sample `from_sample` on."""
        hidden = np.zeros_like(self.present)
        hidden[agent, from_sample:] = True
        return self.hiding(hidden)

    def hiding(self, hidden: np.ndarray) -> World:
        """The world with the agent-samples of `hidden` [A, S] gone: absent, and their states NaN, so
        a human that read them anyway would not drive as before."""

        def blank(array):
            out = array.astype(float, copy=True)
            out[hidden] = np.nan
            return out

        return replace(
            self,
            xy=blank(self.xy),
            heading=blank(self.heading),
            velocity=blank(self.velocity),
            accel=blank(self.accel),
            present=self.present & ~hidden,
        )


@dataclass(frozen=True)
class Drive:
    poses: np.ndarray  # [STEPS + 1, 3] rear-axle poses at t = 0 ... 5 s
    perceived: np.ndarray  # [STEPS, A] bool: whom each step's decision read
    arc: np.ndarray  # [STEPS + 1] arc length along the path at each pose
    speeds: np.ndarray  # [STEPS + 1] m/s at each pose


def occluder_corners(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Corners [O, 4, 2] of the static agents (they never move) and their agent indices [O]."""
    index = np.flatnonzero(world.static)
    xy, h = world.xy[index, 0], world.heading[index, 0]
    c, s = np.cos(h), np.sin(h)
    hl, hw = world.half_length[index, None], world.half_width[index, None]
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    corners = (
        xy[:, None, :]
        + (signs[None, :, 0] * hl)[..., None] * np.stack([c, s], -1)[:, None, :]
        + (signs[None, :, 1] * hw)[..., None] * np.stack([-s, c], -1)[:, None, :]
    )
    return corners, index


def hidden_from(
    eye: np.ndarray,
    targets: np.ndarray,
    corners: np.ndarray,
    occluders: np.ndarray,
    target_ids: np.ndarray | None = None,
) -> np.ndarray:
    """[A] bool: the sight line from `eye` to each target crosses a static box other than its own
    (`occluders` and `target_ids`, default 0 ... A - 1, are agent indices)."""
    if not len(corners) or not len(targets):
        return np.zeros(len(targets), bool)
    a, b = corners, np.roll(corners, -1, axis=1)  # edges [O, 4, 2]
    sight = targets - eye  # [A, 2]

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    d1 = cross(sight[:, None, None], a[None] - eye)  # [A, O, 4]
    d2 = cross(sight[:, None, None], b[None] - eye)
    edge = (b - a)[None]
    d3 = cross(edge, eye - a[None])
    d4 = cross(edge, targets[:, None, None] - a[None])
    crosses = ((d1 * d2) <= 0) & ((d3 * d4) <= 0)
    ids = np.arange(len(targets)) if target_ids is None else target_ids
    crosses &= occluders[None, :, None] != ids[:, None, None]
    return crosses.any(axis=(1, 2))


def eye_of(ego_pose: np.ndarray) -> np.ndarray:
    """Where sight lines start: the centre of the ego's box, from its rear-axle pose."""
    return ego_pose[:2] + REAR_AXLE_TO_CENTER * np.array([np.cos(ego_pose[2]), np.sin(ego_pose[2])])


def perceived_at(
    world: World, sample: int, ego_pose: np.ndarray, corners: np.ndarray, occluders: np.ndarray, perception: Perception
) -> np.ndarray:
    """[A] bool: whom the ego at `ego_pose` (rear axle) sees at `sample`, the observation's rule."""
    present = world.present[:, sample].copy()
    occ_present = world.present[occluders, sample]
    xy = world.xy[:, sample]
    eye = eye_of(ego_pose)
    distance = np.hypot(*(xy - ego_pose[:2]).T)
    seen = present & (distance <= perception.radius_m)
    candidates = np.flatnonzero(seen)
    if len(candidates):
        hidden = hidden_from(eye, xy[candidates], corners[occ_present], occluders[occ_present], candidates)
        seen[candidates[hidden]] = False
    chosen = np.flatnonzero(seen)
    chosen = chosen[np.argsort(distance[chosen], kind="stable")][: perception.count]
    out = np.zeros(len(present), bool)
    out[chosen] = True
    return out


HISTORY_GAP_S = 0.5  # the observation's last history keyframe before now


def frame_only_world(world: World, ego_pose: np.ndarray, perception: Perception = Perception()) -> World:
    """The world as the t = 0 observation shows it, for a human that plans from the frame alone: only
    the agents seen at t = 0 (the observation's radius, count and line of sight from `ego_pose`), their
    pasts as logged, and from t = 0 on a forecast instead of their future: along the velocity they
    have now, vehicles at the acceleration their speed change over the last history keyframe gives
    (0.5 s; never the acceleration they applied) until they stop, everyone else at constant velocity."""
    now = world.past_steps
    corners, occluders = occluder_corners(world)
    seen = perceived_at(world, now, ego_pose, corners, occluders, perception)
    gap = round(HISTORY_GAP_S / DT)
    velocity = world.velocity[:, now]
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    before = np.hypot(*world.velocity[:, now - gap].T) if now >= gap else speed
    accel = np.where(world.vehicle & ~world.static, (speed - before) / HISTORY_GAP_S, 0.0)
    direction = np.where(speed[:, None] > 1e-9, velocity / np.maximum(speed, 1e-9)[:, None], 0.0)
    t = np.arange(1, world.xy.shape[1] - now) * DT  # [F] after now
    stop = np.where(accel < 0, speed / np.maximum(-accel, 1e-9), np.inf)
    moving = np.minimum(t[None], stop[:, None])  # [A, F]: time spent moving
    distance = speed[:, None] * moving + 0.5 * accel[:, None] * moving**2
    future_speed = np.maximum(speed[:, None] + accel[:, None] * t[None], 0.0)
    xy, heading, vel, acc = world.xy.copy(), world.heading.copy(), world.velocity.copy(), world.accel.copy()
    xy[:, now + 1 :] = world.xy[:, now, None] + direction[:, None] * distance[..., None]
    heading[:, now + 1 :] = world.heading[:, now, None]
    vel[:, now + 1 :] = direction[:, None] * future_speed[..., None]
    acc[:, : now + 1] = accel[:, None]  # what the human reads as each agent's acceleration: the estimate
    acc[:, now + 1 :] = np.where(future_speed > 0, accel[:, None], 0.0)
    return replace(world, xy=xy, heading=heading, velocity=vel, accel=acc, present=world.present & seen[:, None])


@dataclass(frozen=True)
class ArcPath:
    """A path indexed by arc length: its poses at any arc length, clamped to its ends."""

    arc: np.ndarray  # [N] arc length at each point
    xs: np.ndarray
    ys: np.ndarray
    hs: np.ndarray  # heading, unwrapped

    @classmethod
    def of(cls, path: np.ndarray) -> ArcPath:
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
        return cls(arc, path[:, 0], path[:, 1], np.unwrap(path[:, 2]))

    def at(self, s: np.ndarray) -> np.ndarray:
        """Poses [len(s), 3] at arc lengths `s`."""
        s = np.clip(s, 0.0, self.arc[-1])
        return np.stack(
            [np.interp(s, self.arc, self.xs), np.interp(s, self.arc, self.ys), np.interp(s, self.arc, self.hs)], -1
        )


def interp_path(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses [len(s), 3] at arc lengths `s` along a path [N, 3] (clamped to its ends)."""
    return ArcPath.of(path).at(s)


def _path_frame(path: np.ndarray, table: ArcPath, xy: np.ndarray):
    """Arc length, signed lateral offset and the path heading at the nearest point of each xy [N, 2]
    (NaN for a NaN point: a blanked sample)."""
    line = shapely.LineString(path[:, :2])
    along, lateral, heading = (np.full(len(xy), np.nan) for _ in range(3))
    known = np.isfinite(xy).all(axis=1)
    points = shapely.points(xy[known])
    along[known] = shapely.line_locate_point(line, points)
    foot = shapely.get_coordinates(shapely.line_interpolate_point(line, along[known]))
    heading[known] = np.interp(along[known], table.arc, table.hs)
    normal = np.stack([-np.sin(heading[known]), np.cos(heading[known])], axis=-1)
    lateral[known] = np.sum((xy[known] - foot) * normal, axis=-1)
    return along, lateral, heading


class Human:
    """The human of one scene: everything that does not change when agents are cut, computed once."""

    def __init__(
        self,
        path: np.ndarray,
        s0: float,
        v0: float,
        desired: float,
        world: World,
        reaction_steps: int,
        stop_at: float | None,
    ):
        """`path` [N, 3] is the ego's route, `s0` its arc length at t = 0, `stop_at` a red light's stop
        line (arc length from s0) or None."""
        self.world, self.s0, self.v0, self.desired = world, s0, v0, desired
        self.reaction_steps, self.stop_at = reaction_steps, stop_at
        self.path = ArcPath.of(path)
        self.curve_speed = _curve_speeds(self.path.arc, self.path.hs, desired)
        n, samples = world.xy.shape[:2]
        along, lateral, heading = (
            (a.reshape(n, samples) for a in _path_frame(path, self.path, world.xy.reshape(-1, 2)))
            if n
            else (np.zeros((0, samples)),) * 3
        )
        self.ahead = along - s0  # arc length ahead of the ego's t = 0 position
        self.across = lateral
        c, s = np.cos(heading), np.sin(heading)
        self.along_speed = world.velocity[..., 0] * c + world.velocity[..., 1] * s
        self.across_speed = -world.velocity[..., 0] * s + world.velocity[..., 1] * c
        self.along_accel = world.accel * np.cos(world.heading - heading)
        self.corners, self.occluders = occluder_corners(world)
        self.reach = world.half_width + EGO_HALF_WIDTH + CLEARANCE_M
        self.horizon = reaction_steps * DT + np.arange(LOOKAHEAD_STEPS + 1) * DT  # from what it saw onward
        self.past_poses = self.path.at(s0 - v0 * DT * np.arange(world.past_steps, 0, -1))  # the log before t = 0

    def drive(self, perception: Perception = Perception(), steps: int = STEPS) -> Drive:
        """The human's poses; `steps` < STEPS stops early (the poses after it stay zero)."""
        world = self.world
        n, past, tau = len(world.xy), world.past_steps, self.reaction_steps
        s, v = 0.0, self.v0
        poses = np.zeros((STEPS + 1, 3))
        arc, speeds = np.zeros(STEPS + 1), np.zeros(STEPS + 1)
        perceived = np.zeros((STEPS, n), bool)
        for k in range(min(steps, STEPS) + 1):
            poses[k] = self.path.at(np.array([self.s0 + s]))[0]
            arc[k], speeds[k] = self.s0 + s, v
            if k == steps:
                break
            q = past + k - tau  # the sample it reacts to
            ego_then = self.past_poses[q] if q < past else poses[q - past]
            gap, lead_v = 1e9, v
            if n:
                seen = perceived_at(world, q, ego_then, self.corners, self.occluders, perception)
                perceived[k] = seen
                gap, lead_v = self._nearest_in_way(np.flatnonzero(seen), q, s, gap, lead_v)
            if self.stop_at is not None and self.stop_at > s:
                g = self.stop_at - s - EGO_FRONT_LENGTH
                if g < gap:
                    gap, lead_v = g, 0.0
            desired = self._speed_for_curves(self.s0 + s)
            accel = idm(v, desired, max(gap, 0.1), v - lead_v, a_max=1.2, b=3.0, s0=3.0, headway=2.0)
            v = max(v + accel * DT, 0.0)
            s = s + v * DT
        return Drive(poses, perceived, arc, speeds)

    def _speed_for_curves(self, at: float) -> float:
        """The speed from which the curves ahead can be reached braking at CURVE_BRAKE (the map is
        known: a driver slows for a turn it sees coming)."""
        arc = self.path.arc
        ahead = (arc >= at) & (arc <= at + CURVE_LOOKAHEAD_M)
        if not ahead.any():
            return self.desired
        reachable = np.sqrt(self.curve_speed[ahead] ** 2 + 2 * CURVE_BRAKE * (arc[ahead] - at))
        return float(min(self.desired, reachable.min()))

    def _nearest_in_way(self, j: np.ndarray, q: int, s: float, gap: float, lead_v: float) -> tuple[float, float]:
        """The gap to, and speed of, the nearest perceived agent forecast to be in the ego's way."""
        if not len(j):
            return gap, lead_v
        vs = self.along_speed[j, q]
        a = np.where(self.world.vehicle[j] & (vs > 0), np.clip(self.along_accel[j, q], -8.0, 1.0), 0.0)
        stop = np.where(a < 0, vs / np.maximum(-a, 1e-9), np.inf)
        t = np.minimum(self.horizon[None], stop[:, None])
        ahead = self.ahead[j, q, None] + vs[:, None] * t + 0.5 * a[:, None] * t**2
        across = self.across[j, q, None] + self.across_speed[j, q, None] * self.horizon[None]
        in_way = np.abs(across) < self.reach[j, None]
        first = np.argmax(in_way, axis=1)
        rows = np.arange(len(j))
        obj_s = ahead[rows, first]
        g = obj_s - s - EGO_FRONT_LENGTH - self.world.half_length[j] - 1.0
        ok = in_way.any(axis=1) & (obj_s > s - 1.0)
        if not ok.any():
            return gap, lead_v
        best = np.flatnonzero(ok)[np.argmin(g[ok])]
        if g[best] >= gap:
            return gap, lead_v
        speed = vs[best] + a[best] * t[best, 0]
        return float(g[best]), (max(float(speed), 0.0) if first[best] == 0 else 0.0)


def _curve_speeds(arc: np.ndarray, heading: np.ndarray, limit: float) -> np.ndarray:
    """The speed at each path point that keeps the lateral acceleration within CURVE_LATERAL, with
    the curvature smoothed over CURVE_WINDOW_M (the joins of lane pieces are not curves)."""
    if len(arc) < 3:
        return np.full(len(arc), limit)
    grid = np.arange(0.0, arc[-1] + 1.0, 1.0)
    h = np.interp(grid, arc, heading)
    window = int(CURVE_WINDOW_M)
    smooth = np.convolve(np.gradient(h, grid), np.ones(window) / window, mode="same")
    curvature = np.abs(np.interp(arc, grid, smooth))
    return np.minimum(limit, np.sqrt(CURVE_LATERAL / np.maximum(curvature, 1e-6)))


def idm(
    v: float,
    v0: float,
    gap: float,
    dv: float,
    a_max: float = 1.5,
    b: float = 2.0,
    s0: float = 2.0,
    headway: float = 1.5,
) -> float:
    """The intelligent driver model's acceleration."""
    s_star = s0 + max(0.0, v * headway + v * dv / (2 * np.sqrt(a_max * b)))
    free = 1 - (v / max(v0, 0.1)) ** 4
    return float(np.clip(a_max * (free - (s_star / max(gap, 0.1)) ** 2), -8.0, a_max))
