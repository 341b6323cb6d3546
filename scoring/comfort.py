"""Comfort: nuPlan's six bounds on Savitzky-Golay estimates (`pdm_comfort_metrics.py`).

v1 (C) runs on the 41 simulated states at the rear axle. v2's history comfort (HC) runs on the
ego history + simulation, with longitudinal / lateral acceleration moved to the box centre.
Upstream quirks kept: the yaw window is always 5; series are rounded to 8 decimals.
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np
from scipy.signal import savgol_filter

from navplan.data.constants import (
    MAX_ABS_LAT_ACCEL,
    MAX_ABS_LON_JERK,
    MAX_ABS_MAG_JERK,
    MAX_ABS_YAW_ACCEL,
    MAX_ABS_YAW_RATE,
    MAX_LON_ACCEL,
    MIN_LON_ACCEL,
    REAR_AXLE_TO_CENTER,
    SIM_DT,
)
from navplan.scoring.simulation.state_index import StateIndex

HEADING, AX, AY = StateIndex.HEADING, StateIndex.ACCELERATION_X, StateIndex.ACCELERATION_Y
YAW_RATE, YAW_ACCEL = StateIndex.ANGULAR_VELOCITY, StateIndex.ANGULAR_ACCELERATION


@lru_cache(maxsize=64)
def _savgol_operator(n: int, window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    """scipy's `savgol_filter(mode='interp')` is linear in its input: build its n x n matrix once."""
    operator = savgol_filter(np.eye(n), window_length=window, polyorder=poly, deriv=deriv, delta=delta, axis=0)
    operator = np.ascontiguousarray(operator.T)
    operator.flags.writeable = False
    return operator


def _mean_dt(n: int) -> float:
    return float(np.diff(np.arange(n) * SIM_DT).mean())


def is_comfortable_v1(states: np.ndarray) -> np.ndarray:
    """states [K, S, 11] -> C [K] in {0, 1}."""
    return _comfortable(states, False)


def _comfortable(states: np.ndarray, v2: bool) -> np.ndarray:
    """The six bounds of v1's C (rear axle, full-length windows) or v2's HC (box-centre longitudinal
    acceleration, windows of 8 and 15), compiled plan by plan on the numpy version's operators."""
    n = states.shape[1]
    dt = _mean_dt(n)
    jerk_window = 15 if v2 else n
    return _comfort_kernel(
        np.ascontiguousarray(states, dtype=np.float64),
        v2,
        _savgol_operator(n, min(8 if v2 else n, n), 2, 0, 1.0),
        _savgol_operator(n, min(8, n), 2, 0, 1.0),
        _savgol_operator(n, min(jerk_window, n), 2, 1, dt),
        _savgol_operator(n, min(5, n), 3, 2, dt),
        _savgol_operator(n, min(5, n), 2, 1, dt),
        np.array(
            [
                MIN_LON_ACCEL,
                MAX_LON_ACCEL,
                MAX_ABS_LAT_ACCEL,
                MAX_ABS_MAG_JERK,
                MAX_ABS_LON_JERK,
                MAX_ABS_YAW_ACCEL,
                MAX_ABS_YAW_RATE,
                REAR_AXLE_TO_CENTER,
            ]
        ),
    )


@numba.njit(cache=True)
def _round8(value: float) -> float:
    """np.round(value, 8): scale, round half to even, unscale."""
    return np.rint(value * 1e8) / 1e8


@numba.njit(cache=True)
def _smoothed(series, operator, out):
    """out = round(series @ operator, 8) for one series [n]."""
    n = series.shape[0]
    for j in range(n):
        total = 0.0
        for i in range(n):
            total += series[i] * operator[i, j]
        out[j] = _round8(total)


@numba.njit(cache=True)
def _strictly_within(values, low, high) -> bool:
    for v in values:
        if not (v > low and v < high):
            return False
    return True


@numba.njit(cache=True)
def _comfort_kernel(states, v2, acceleration_op, pre_jerk_op, jerk_op, yaw_acceleration_op, yaw_rate_op, bounds):
    min_lon, max_lon, max_lat, max_mag_jerk, max_lon_jerk, max_yaw_accel, max_yaw_rate, rear_to_center = bounds
    k, n = states.shape[0], states.shape[1]
    out = np.zeros(k)
    lon, lat, magnitude, heading = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    smooth, twice = np.empty(n), np.empty(n)
    for p in range(k):
        adjustment = 0.0
        for t in range(n):
            ax, ay = states[p, t, AX], states[p, t, AY]
            if v2:  # nuPlan's rear-axle -> centre shift, both terms on x (center_acceleration)
                lon[t] = ax + rear_to_center * states[p, t, YAW_RATE] ** 2 + rear_to_center * states[p, t, YAW_ACCEL]
            else:
                lon[t] = ax
            lat[t] = ay
            magnitude[t] = np.hypot(ax, ay)
            if t > 0:  # phase_unwrap
                adjustment += np.rint((states[p, t, HEADING] - states[p, t - 1, HEADING]) / (2.0 * np.pi))
            heading[t] = states[p, t, HEADING] - 2.0 * np.pi * adjustment
        _smoothed(lon, acceleration_op, smooth)
        if not _strictly_within(smooth, min_lon, max_lon):
            continue
        _smoothed(lat, acceleration_op, smooth)
        if not _strictly_within(smooth, -max_lat, max_lat):
            continue
        _smoothed(magnitude, pre_jerk_op, smooth)
        _smoothed(smooth, jerk_op, twice)
        if not _strictly_within(twice, -max_mag_jerk, max_mag_jerk):
            continue
        _smoothed(lon, pre_jerk_op, smooth)
        _smoothed(smooth, jerk_op, twice)
        if not _strictly_within(twice, -max_lon_jerk, max_lon_jerk):
            continue
        _smoothed(heading, yaw_acceleration_op, smooth)
        if not _strictly_within(smooth, -max_yaw_accel, max_yaw_accel):
            continue
        _smoothed(heading, yaw_rate_op, smooth)
        if not _strictly_within(smooth, -max_yaw_rate, max_yaw_rate):
            continue
        out[p] = 1.0
    return out


def is_comfortable_v2(states: np.ndarray) -> np.ndarray:
    """v2 `ego_is_comfortable` on a padded series states [K, S, 11] -> [K] in {0, 1}."""
    return _comfortable(states, True)
