"""The numpy / shapely code the compiled scorer replaced, kept verbatim as the
differential tests' reference: each compiled stage must give what its predecessor gave."""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np
import shapely

from navplan.data.constants import (
    AGENT_AHEAD_DEG,
    AGENT_BEHIND_DEG,
    AGENT_CATEGORIES,
    COLLISION_STOPPED_SPEED,
    DRIVING_DIRECTION_COMPLIANCE_M,
    DRIVING_DIRECTION_HORIZON_S,
    DRIVING_DIRECTION_VIOLATION_M,
    EC_ACCELERATION,
    EC_JERK,
    EC_YAW_ACCEL,
    EC_YAW_RATE,
    LANE_KEEPING_DEVIATION_M,
    LANE_KEEPING_STEPS,
    LQR_CURVATURE_RATE_PENALTY,
    LQR_INITIAL_CURVATURE_PENALTY,
    LQR_JERK_PENALTY,
    MAX_ABS_LAT_ACCEL,
    MAX_ABS_LON_JERK,
    MAX_ABS_MAG_JERK,
    MAX_ABS_YAW_ACCEL,
    MAX_ABS_YAW_RATE,
    MAX_LON_ACCEL,
    MIN_LON_ACCEL,
    REAR_AXLE_TO_CENTER,
    SIM_DT,
    TTC_STOPPED_SPEED,
)
from navplan.data.geometry import principal_value, wrap_angle
from navplan.scoring.box_intersection import convex_intersects, relative_angle
from navplan.scoring.comfort import AX, AY, HEADING, YAW_ACCEL, YAW_RATE
from navplan.scoring.comfort import _savgol_operator as savgol_operator

_AHEAD = np.deg2rad(AGENT_AHEAD_DEG)
_BEHIND = np.deg2rad(AGENT_BEHIND_DEG)


@lru_cache(maxsize=4)
def _jerk_regulariser(m: int) -> np.ndarray:
    """R^T R for R = [0 | D], D the (M-2) x (M-1) first difference: penalises jerk, not v0."""
    banded = np.zeros((m - 2, m - 1))
    eye = np.eye(m - 2)
    banded[:, 1:] = eye
    banded[:, :-1] = -eye
    r = np.block([np.zeros((m - 2, 1)), banded])
    return r.T @ r


@lru_cache(maxsize=4)
def _velocity_solver(m: int, dt: float) -> np.ndarray:
    """(C^T C + lambda R^T R)^-1 C^T for the velocity fit: C[i, 0] = dt, C[i, j] = dt^2 for 1 <= j <= i."""
    c = np.tril(np.full((m, m), dt**2))
    c[:, 0] = dt
    normal = c.T @ c + LQR_JERK_PENALTY * _jerk_regulariser(m)
    return np.linalg.solve(normal, c.T)


def fit_profiles(poses: np.ndarray, dt: float = SIM_DT) -> tuple[np.ndarray, np.ndarray]:
    """Reference poses [K, M+1, 3] -> (velocity [K, M], curvature [K, M])."""
    k = poses.shape[0]
    diffs = np.diff(poses, axis=1)
    xy = diffs[..., :2]
    dh = wrap_angle(diffs[..., 2])
    m = xy.shape[1]

    # Each displacement is (cos h_i, sin h_i) times a heading-free row of C, so A^T A = C^T C
    # (cos^2 + sin^2 = 1) is one constant matrix and only A^T y depends on the plan.
    headings = poses[:, :-1, 2]
    along = np.cos(headings) * xy[..., 0] + np.sin(headings) * xy[..., 1]  # [K, M]
    solution = (along[:, None, :] * _velocity_solver(m, dt)[None]).sum(axis=-1)  # row by row: batch-independent
    velocity = _integrate(solution[:, 0], solution[:, 1:], dt)

    a = np.repeat(np.tri(m)[None], k, axis=0)
    a[:, :, 0] = velocity * dt
    a[:, 1:, 1:] *= (velocity * dt**2)[:, None, 1:].transpose(0, 2, 1)
    q = LQR_CURVATURE_RATE_PENALTY * np.eye(m)
    q[0, 0] = LQR_INITIAL_CURVATURE_PENALTY
    a_t = a.transpose(0, 2, 1)
    solution = _solve(a_t @ a + q, np.einsum("bij,bj->bi", a_t, dh))
    curvature = _integrate(solution[:, 0], solution[:, 1:], dt)
    return velocity, curvature


def _solve(normal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Regularised normal equations. Upstream multiplies by `pinv`; the matrices are symmetric
    positive definite, so an LU solve gives the same solution (to ~1e-12) at a tenth of the cost."""
    return np.linalg.solve(normal, rhs[..., None])[..., 0]


def _integrate(initial: np.ndarray, derivatives: np.ndarray, dt: float) -> np.ndarray:
    """initial + [0, cumsum(derivatives * dt)] (np.pad's padding, without its per-call overhead)."""
    out = np.zeros(derivatives.shape[:-1] + (derivatives.shape[-1] + 1,))
    np.cumsum(derivatives * dt, axis=-1, out=out[..., 1:])
    return initial[..., None] + out


def _smooth(series: np.ndarray, window: int, poly: int = 2, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    n = series.shape[-1]
    return series @ savgol_operator(n, min(window, n), poly, deriv, float(delta))


def _acceleration(series: np.ndarray, window: int = 8) -> np.ndarray:
    return np.round(_smooth(series, window), 8)


def _jerk(acceleration_series: np.ndarray, window: int, dt: float) -> np.ndarray:
    return np.round(_smooth(_acceleration(acceleration_series), window, deriv=1, delta=dt), 8)


def phase_unwrap(headings: np.ndarray) -> np.ndarray:
    adjustments = np.zeros_like(headings)
    adjustments[..., 1:] = np.cumsum(np.round(np.diff(headings, axis=-1) / (2.0 * np.pi)), axis=-1)
    return headings - 2.0 * np.pi * adjustments


def yaw_rate(states: np.ndarray, dt: float) -> np.ndarray:
    return np.round(_smooth(phase_unwrap(states[..., HEADING]), 5, poly=2, deriv=1, delta=dt), 8)


def yaw_acceleration(states: np.ndarray, dt: float, poly: int) -> np.ndarray:
    return np.round(_smooth(phase_unwrap(states[..., HEADING]), 5, poly=poly, deriv=2, delta=dt), 8)


def _within(values: np.ndarray, low: float, high: float) -> np.ndarray:
    return np.all((values > low) & (values < high), axis=-1)


def _mean_dt(n: int) -> float:
    return float(np.diff(np.arange(n) * SIM_DT).mean())


def is_comfortable_v1(states: np.ndarray) -> np.ndarray:
    """states [K, S, 11] -> C [K] in {0, 1}."""
    n = states.shape[1]
    dt = _mean_dt(n)
    magnitude = np.hypot(states[..., AX], states[..., AY])
    checks = (
        _within(_acceleration(states[..., AX], window=n), MIN_LON_ACCEL, MAX_LON_ACCEL),
        _within(_acceleration(states[..., AY], window=n), -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL),
        _within(_jerk(magnitude, n, dt), -MAX_ABS_MAG_JERK, MAX_ABS_MAG_JERK),
        _within(_jerk(states[..., AX], n, dt), -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK),
        _within(yaw_acceleration(states, dt, poly=3), -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL),
        _within(yaw_rate(states, dt), -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE),
    )
    return np.all(np.stack(checks, axis=-1), axis=-1).astype(np.float64)


def center_acceleration(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """nuPlan's rear-axle -> centre shift, both terms added to the x component only."""
    ax = (
        states[..., AX]
        + REAR_AXLE_TO_CENTER * states[..., YAW_RATE] ** 2
        + REAR_AXLE_TO_CENTER * states[..., YAW_ACCEL]
    )
    return ax, states[..., AY]


def is_comfortable_v2(states: np.ndarray) -> np.ndarray:
    """v2 `ego_is_comfortable` on a padded series states [K, S, 11] -> [K] in {0, 1}."""
    n = states.shape[1]
    dt = _mean_dt(n)
    ax, ay = center_acceleration(states)
    magnitude = np.hypot(states[..., AX], states[..., AY])
    checks = (
        _within(_acceleration(ax), MIN_LON_ACCEL, MAX_LON_ACCEL),
        _within(_acceleration(ay), -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL),
        _within(_jerk(magnitude, 15, dt), -MAX_ABS_MAG_JERK, MAX_ABS_MAG_JERK),
        _within(_jerk(ax, 15, dt), -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK),
        _within(yaw_acceleration(states, dt, poly=3), -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL),
        _within(yaw_rate(states, dt), -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE),
    )
    return np.all(np.stack(checks, axis=-1), axis=-1).astype(np.float64)


@numba.njit
def ttc_kernel(
    ego_corners,
    ego_circles,
    ego_states,
    risky_area,
    agent_corners,
    agent_circles,
    agent_centers,
    agent_valid,
    offsets,
    last_step,
):
    """risky_area [K, S]: multiple lanes, off-road, or rear axle in an intersection."""
    k_plans = ego_corners.shape[0]
    n_agents = agent_corners.shape[0]
    scores = np.ones(k_plans)
    times = np.full(k_plans, np.inf)
    moved = np.zeros((4, 2))
    for p in range(k_plans):
        ignored = np.zeros(n_agents, dtype=np.bool_)
        for k in range(last_step + 1):
            vx, vy = ego_states[p, k, 3], ego_states[p, k, 4]
            speed = np.hypot(vx, vy)
            heading = ego_states[p, k, 2]
            dx, dy = np.cos(heading) * speed, np.sin(heading) * speed
            for j in range(offsets.shape[0]):
                delta = offsets[j] * SIM_DT
                kk = k + offsets[j]
                for c in range(4):
                    moved[c, 0] = ego_corners[p, k, c, 0] + dx * delta
                    moved[c, 1] = ego_corners[p, k, c, 1] + dy * delta
                ecx = ego_circles[p, k, 0] + dx * delta
                ecy = ego_circles[p, k, 1] + dy * delta
                er = ego_circles[p, k, 2]
                for a in range(n_agents):
                    if ignored[a] or not agent_valid[a, kk] or speed < TTC_STOPPED_SPEED:
                        continue
                    reach = er + agent_circles[a, kk, 2]
                    if (ecx - agent_circles[a, kk, 0]) ** 2 + (ecy - agent_circles[a, kk, 1]) ** 2 > reach * reach:
                        continue
                    box = agent_corners[a, kk]
                    if not convex_intersects(moved, box):
                        continue
                    angle = relative_angle(
                        ego_states[p, k, 0],
                        ego_states[p, k, 1],
                        heading,
                        agent_centers[a, kk, 0],
                        agent_centers[a, kk, 1],
                    )
                    if angle < _AHEAD or (risky_area[p, k] and not angle > _BEHIND):
                        scores[p] = 0.0
                        times[p] = min(times[p], k)
                    else:
                        ignored[a] = True
    return scores, times


@numba.njit
def nc_kernel(
    ego_corners,
    ego_circles,
    ego_states,
    lateral_at_fault,
    agent_corners,
    agent_circles,
    agent_centers,
    agent_valid,
    is_agent,
    is_stopped,
):
    """ego_corners [K, S, 4, 2]; ego_states [K, S, 11]; lateral_at_fault [K, S] (multiple lanes or
    off-road); agents [A, >=S, ...]. Returns (score [K], first at-fault step [K], inf if none)."""
    k_plans, steps = ego_corners.shape[0], ego_corners.shape[1]
    n_agents = agent_corners.shape[0]
    scores = np.ones(k_plans)
    times = np.full(k_plans, np.inf)
    segment = np.zeros((2, 2))
    for p in range(k_plans):
        ignored = np.zeros(n_agents, dtype=np.bool_)
        for k in range(steps):
            ego = ego_corners[p, k]
            for a in range(n_agents):
                if ignored[a] or not agent_valid[a, k]:
                    continue
                reach = ego_circles[p, k, 2] + agent_circles[a, k, 2]
                if (ego_circles[p, k, 0] - agent_circles[a, k, 0]) ** 2 + (
                    ego_circles[p, k, 1] - agent_circles[a, k, 1]
                ) ** 2 > reach * reach:
                    continue
                box = agent_corners[a, k]
                if not convex_intersects(ego, box):
                    continue
                speed = np.hypot(ego_states[p, k, 3], ego_states[p, k, 4])
                if speed <= COLLISION_STOPPED_SPEED:
                    at_fault = False
                elif is_stopped[a]:
                    at_fault = True
                elif (
                    relative_angle(
                        ego_states[p, k, 0],
                        ego_states[p, k, 1],
                        ego_states[p, k, 2],
                        agent_centers[a, k, 0],
                        agent_centers[a, k, 1],
                    )
                    > _BEHIND
                ):
                    at_fault = False
                else:
                    segment[0] = ego[0]
                    segment[1] = ego[3]
                    if convex_intersects(segment, box):
                        at_fault = True
                    else:
                        at_fault = lateral_at_fault[p, k]
                if at_fault:
                    scores[p] = min(scores[p], 0.0 if is_agent[a] else 0.5)
                    times[p] = min(times[p], k)
                else:
                    ignored[a] = True
    return scores, times


def interpolate_poses(knots_us, poses, query_us):
    unwrapped = poses.copy()
    unwrapped[..., 2] = np.unwrap(poses[..., 2], axis=1)
    x = knots_us.astype(np.float64)
    q = np.clip(query_us, knots_us[0], knots_us[-1]).astype(np.float64)
    hi = np.clip(np.searchsorted(x, q), 1, len(x) - 1)
    lo = hi - 1
    slope = (unwrapped[:, hi] - unwrapped[:, lo]) / (x[hi] - x[lo])[None, :, None]
    out = slope * (q - x[lo])[None, :, None] + unwrapped[:, lo]
    out[..., 2] = principal_value(out[..., 2])
    return out


def driving_direction_compliance(centers, oncoming):
    step = np.zeros(oncoming.shape)
    step[:, 1:] = np.linalg.norm(centers[:, 1:] - centers[:, :-1], axis=-1)
    step[~oncoming] = 0.0
    horizon = int(DRIVING_DIRECTION_HORIZON_S / SIM_DT)
    cumulative = np.concatenate([np.zeros((step.shape[0], 1)), np.cumsum(step, axis=1)], axis=1)
    idx = np.arange(step.shape[1])
    window = cumulative[:, idx + 1] - cumulative[:, np.maximum(0, idx - horizon)]
    worst = window.max(axis=-1)
    return np.where(
        worst < DRIVING_DIRECTION_COMPLIANCE_M, 1.0, np.where(worst < DRIVING_DIRECTION_VIOLATION_M, 0.5, 0.0)
    )


def lane_keeping(linestring, centers, in_intersection):
    k, s = in_intersection.shape
    deviation = shapely.distance(linestring, shapely.points(centers.reshape(-1, 2))).reshape(k, s)
    far = deviation > LANE_KEEPING_DEVIATION_M
    out = np.ones(k)
    for p in range(k):
        counter = 0
        for step in range(s):
            if in_intersection[p, step]:
                continue
            counter = counter + 1 if far[p, step] else 0
            if counter >= LANE_KEEPING_STEPS:
                out[p] = 0.0
                break
    return out


def traffic_light_compliance(ego_polygons, lights):
    out = np.ones(ego_polygons.shape[0])
    for shape, red in lights:
        hits = shapely.intersects(ego_polygons, shape) & red[None, : ego_polygons.shape[1]]
        out[hits.any(axis=1)] = 0.0
    return out


def interpolate_tracks(scene, horizon_s: float, dt: float = SIM_DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(poses [A, S, 3], velocities [A, S, 2], valid [A, S]) at 10 Hz from keyframes <= horizon."""
    steps = int(round(horizon_s / dt)) + 1
    times = np.arange(steps) * dt
    keep = scene.agent_times <= horizon_s + 1e-9
    key_times = scene.agent_times[keep]
    n = scene.num_agents
    poses = np.zeros((n, steps, 3))
    velocities = np.zeros((n, steps, 2))
    valid = np.zeros((n, steps), bool)
    static = ~np.isin(scene.agent_categories, list(AGENT_CATEGORIES))
    for i in range(n):
        frames = np.flatnonzero(scene.agent_valid[i, keep])
        if len(frames) == 0:
            continue
        t = key_times[frames]
        values = np.concatenate([scene.agent_poses[i, keep][frames], scene.agent_velocities[i, keep][frames]], axis=1)
        if static[i]:
            values[:, 3:] = 0.0
        if len(frames) == 1:
            poses[i], velocities[i], valid[i] = values[0, :3], values[0, 3:], True
            continue
        values[:, 2] = np.unwrap(values[:, 2])
        inside = (times >= t[0] - 1e-9) & (times <= t[-1] + 1e-9)
        q = times[inside]
        hi = np.clip(np.searchsorted(t, q), 1, len(t) - 1)
        lo = hi - 1
        slope = (values[hi] - values[lo]) / (t[hi] - t[lo])[:, None]
        interp = slope * (q - t[lo])[:, None] + values[lo]
        interp[:, 2] = wrap_angle(interp[:, 2])
        poses[i, inside], velocities[i, inside], valid[i, inside] = interp[:, :3], interp[:, 3:], True
    return poses, velocities, valid


def _ec_features(states: np.ndarray) -> tuple[np.ndarray, ...]:
    dt = _mean_dt(states.shape[1])
    magnitude = np.hypot(states[..., AX], states[..., AY])
    return (
        _acceleration(magnitude),
        _jerk(magnitude, 15, dt),
        yaw_rate(states, dt),
        yaw_acceleration(states, dt, poly=2),
    )


def extended_comfort(current: np.ndarray, previous: np.ndarray, frame_gap_s: float = 0.5) -> np.ndarray:
    """current, previous: simulated states [K, 41, 11] -> EC [K] in {0, 1}."""
    offset = int(round(frame_gap_s / SIM_DT))
    cur = current[:, : current.shape[1] - offset]
    prev = previous[:, offset:]
    bounds = (EC_ACCELERATION, EC_JERK, EC_YAW_RATE, EC_YAW_ACCEL)
    ok = np.ones(current.shape[0], bool)
    for a, b, bound in zip(_ec_features(cur), _ec_features(prev), bounds, strict=False):
        ok &= np.sqrt(np.mean((a - b) ** 2, axis=1)) <= bound
    return ok.astype(np.float64)
