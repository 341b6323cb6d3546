"""Plan -> the 41-state 10 Hz reference NAVSIM tracks (`pdm_score.transform_trajectory`).

Times go through integer microseconds exactly as nuPlan's `InterpolatedTrajectory` does, including
the truncation of `int(t * 1e6)` that puts some query times 1 us before a knot.
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np

from navplan.data.constants import PLAN_INTERVAL_S, SIM_DT, SIM_STEPS
from navplan.data.geometry import relative_to_absolute


@lru_cache(maxsize=4096)
def query_times_us(t0_us: int, horizon_s: float = SIM_STEPS * SIM_DT, dt: float = SIM_DT) -> np.ndarray:
    """`get_trajectory_as_array`'s sample times: arange(0, horizon + dt, dt) + t0, as int us
    (read-only: a function of the scene's time alone, kept for every later call)."""
    times_s = np.arange(0.0, horizon_s + dt, dt) + t0_us * 1e-6
    return _read_only(np.array([int(t * 1e6) for t in times_s], dtype=np.int64))


@lru_cache(maxsize=4096)
def plan_knot_times_us(t0_us: int, num_poses: int, interval: float = PLAN_INTERVAL_S) -> np.ndarray:
    """`_get_fixed_timesteps`: the current time, then arange(0, horizon, dt) + dt + t0, as int us
    (read-only, kept as `query_times_us`)."""
    times_s = np.arange(0.0, num_poses * interval, interval) + interval + t0_us * 1e-6
    return _read_only(np.array([t0_us] + [int(t * 1e6) for t in times_s], dtype=np.int64))


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def interpolate_linear(knots_us: np.ndarray, values: np.ndarray, query_us: np.ndarray) -> np.ndarray:
    """scipy `interp1d(kind='linear')` along axis 1 of values [K, N, D], same formula and rounding."""
    x = knots_us.astype(np.float64)
    q = np.clip(query_us, knots_us[0], knots_us[-1]).astype(np.float64)
    hi = np.clip(np.searchsorted(x, q), 1, len(x) - 1)
    lo = hi - 1
    slope = (values[:, hi] - values[:, lo]) / (x[hi] - x[lo])[None, :, None]
    return slope * (q - x[lo])[None, :, None] + values[:, lo]


def interpolate_poses(knots_us: np.ndarray, poses: np.ndarray, query_us: np.ndarray) -> np.ndarray:
    """Poses [K, N, 3] at query times: x, y linear; heading unwrapped, linear, principal value
    (numpy's `unwrap` and `interpolate_linear`, compiled with the same operations in the same order)."""
    x = knots_us.astype(np.float64)
    q = np.clip(query_us, knots_us[0], knots_us[-1]).astype(np.float64)
    hi = np.clip(np.searchsorted(x, q), 1, len(x) - 1)
    return _interpolate_poses(np.ascontiguousarray(poses, dtype=np.float64), x, q, hi)


@numba.njit(cache=True)
def _interpolate_poses(poses, x, q, hi):
    k, n = poses.shape[0], poses.shape[1]
    out = np.empty((k, len(q), 3))
    heading = np.empty(n)
    period = 2.0 * np.pi
    for p in range(k):
        # np.unwrap(discont=pi, period=2 pi): remainder of dd + pi, the boundary kept for rising steps
        heading[0] = poses[p, 0, 2]
        correction = 0.0
        for i in range(1, n):
            dd = poses[p, i, 2] - poses[p, i - 1, 2]
            ddmod = (dd - (-np.pi)) % period + (-np.pi)
            if ddmod == -np.pi and dd > 0:
                ddmod = np.pi
            step = ddmod - dd
            if abs(dd) < np.pi:
                step = 0.0
            correction += step
            heading[i] = poses[p, i, 2] + correction
        for t in range(len(q)):
            h = hi[t]
            lo = h - 1
            span = x[h] - x[lo]
            offset = q[t] - x[lo]
            out[p, t, 0] = (poses[p, h, 0] - poses[p, lo, 0]) / span * offset + poses[p, lo, 0]
            out[p, t, 1] = (poses[p, h, 1] - poses[p, lo, 1]) / span * offset + poses[p, lo, 1]
            value = (heading[h] - heading[lo]) / span * offset + heading[lo]
            out[p, t, 2] = (value + np.pi) % period - np.pi  # principal_value
    return out


def plans_to_reference(
    plans: np.ndarray, ego_pose: np.ndarray, t0_us: int, interval_s: float = PLAN_INTERVAL_S
) -> np.ndarray:
    """Ego-frame plans [K, N, 3], `interval_s` apart (NAVSIM's 0.5 s, or a 0.1 s vocabulary's) ->
    global reference poses [K, 41, 3] starting at the ego pose."""
    k, n, _ = plans.shape
    absolute = relative_to_absolute(ego_pose, plans)
    knots = np.concatenate([np.broadcast_to(ego_pose[:3], (k, 1, 3)), absolute], axis=1)
    return interpolate_poses(plan_knot_times_us(t0_us, n, interval_s), knots, query_times_us(t0_us))


def plans_to_reference_many(plans: np.ndarray, ego_poses: np.ndarray, t0_us: np.ndarray) -> np.ndarray:
    """`plans_to_reference` with one ego pose [K, 3] and start time [K] per plan, bit for bit.

    Interpolation only sees differences of integer microsecond times, which float64 holds
    exactly, so plans whose scenes share a relative time pattern are interpolated together."""
    k, n, _ = plans.shape
    absolute = relative_to_absolute(ego_poses[:, :3].T[:, :, None], plans)
    knots = np.concatenate([ego_poses[:, None, :3], absolute], axis=1)
    out = np.empty((k, SIM_STEPS + 1, 3))
    patterns: dict[bytes, tuple[np.ndarray, np.ndarray, list[int]]] = {}
    for i, t0 in enumerate(np.asarray(t0_us, dtype=np.int64)):
        knot_us, query_us = plan_knot_times_us(int(t0), n) - t0, query_times_us(int(t0)) - t0
        key = knot_us.tobytes() + query_us.tobytes()
        patterns.setdefault(key, (knot_us, query_us, []))[2].append(i)
    for knot_us, query_us, rows in patterns.values():
        out[rows] = interpolate_poses(knot_us, knots[rows], query_us)
    return out
