"""Comfort: nuPlan's six bounds on Savitzky-Golay estimates (`pdm_comfort_metrics.py`).

v1 (C) runs on the 41 simulated states at the rear axle. v2's history comfort (HC) runs on the
ego history + simulation, with longitudinal / lateral acceleration moved to the box centre.
Upstream quirks kept: the yaw window is always 5; series are rounded to 8 decimals.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

from navplan.envs.constants import (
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
from navplan.envs.simulation.state_index import StateIndex

HEADING, AX, AY = StateIndex.HEADING, StateIndex.ACCELERATION_X, StateIndex.ACCELERATION_Y
YAW_RATE, YAW_ACCEL = StateIndex.ANGULAR_VELOCITY, StateIndex.ANGULAR_ACCELERATION


@lru_cache(maxsize=64)
def _savgol_operator(n: int, window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    """scipy's `savgol_filter(mode='interp')` is linear in its input: build its n x n matrix once."""
    return savgol_filter(np.eye(n), window_length=window, polyorder=poly, deriv=deriv, delta=delta, axis=0).T


def _smooth(series: np.ndarray, window: int, poly: int = 2, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    n = series.shape[-1]
    return series @ _savgol_operator(n, min(window, n), poly, deriv, float(delta))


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
