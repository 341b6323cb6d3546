"""EC, two-frame extended comfort: RMS differences between the plan of this frame and the plan
of the previous frame over their common 3.5 s (`ego_is_two_frame_extended_comfort`).

The four smoothed series (acceleration and jerk magnitude, yaw rate and acceleration) are
compiled plan by plan as in `comfort`; the RMS is numpy's mean over each series, as before."""

from __future__ import annotations

import numba
import numpy as np

from navplan.data.constants import EC_ACCELERATION, EC_JERK, EC_YAW_ACCEL, EC_YAW_RATE, SIM_DT
from navplan.scoring.comfort import AX, AY, HEADING, _mean_dt, _savgol_operator, _smoothed


def _features(states: np.ndarray) -> np.ndarray:
    """[4, K, n]: acceleration magnitude, jerk magnitude, yaw rate, yaw acceleration."""
    n = states.shape[1]
    dt = _mean_dt(n)
    return _features_kernel(
        np.ascontiguousarray(states, dtype=np.float64),
        _savgol_operator(n, min(8, n), 2, 0, 1.0),
        _savgol_operator(n, min(15, n), 2, 1, dt),
        _savgol_operator(n, min(5, n), 2, 1, dt),
        _savgol_operator(n, min(5, n), 2, 2, dt),
    )


@numba.njit(cache=True)
def _features_kernel(states, acceleration_op, jerk_op, yaw_rate_op, yaw_acceleration_op):
    k, n = states.shape[0], states.shape[1]
    out = np.empty((4, k, n))
    magnitude, heading = np.empty(n), np.empty(n)
    for p in range(k):
        adjustment = 0.0
        for t in range(n):
            magnitude[t] = np.hypot(states[p, t, AX], states[p, t, AY])
            if t > 0:  # phase_unwrap
                adjustment += np.rint((states[p, t, HEADING] - states[p, t - 1, HEADING]) / (2.0 * np.pi))
            heading[t] = states[p, t, HEADING] - 2.0 * np.pi * adjustment
        _smoothed(magnitude, acceleration_op, out[0, p])
        _smoothed(out[0, p], jerk_op, out[1, p])
        _smoothed(heading, yaw_rate_op, out[2, p])
        _smoothed(heading, yaw_acceleration_op, out[3, p])
    return out


FRAME_OFFSET = round(0.5 / SIM_DT)  # consecutive NAVSIM frames are 0.5 s apart: 5 simulation steps


def extended_comfort(current: np.ndarray, previous: np.ndarray, offset: int = FRAME_OFFSET) -> np.ndarray:
    """current, previous: simulated states [K, T, 11] of frames `offset` steps apart -> EC [K] in
    {0, 1}, on the T - offset instants both cover."""
    cur = _features(current[:, : current.shape[1] - offset])
    prev = _features(previous[:, offset:])
    rms = np.sqrt(np.mean((cur - prev) ** 2, axis=2))  # [4, K]
    bounds = np.array([EC_ACCELERATION, EC_JERK, EC_YAW_RATE, EC_YAW_ACCEL])[:, None]
    return np.all(rms <= bounds, axis=0).astype(np.float64)
