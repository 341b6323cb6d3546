"""EC, two-frame extended comfort: RMS differences between the plan of this frame and the plan
of the previous frame over their common 3.5 s (`ego_is_two_frame_extended_comfort`)."""

from __future__ import annotations

import numpy as np

from navplan.envs.constants import EC_ACCELERATION, EC_JERK, EC_YAW_ACCEL, EC_YAW_RATE, SIM_DT
from navplan.envs.scoring.comfort import (
    AX,
    AY,
    _acceleration,
    _jerk,
    _mean_dt,
    yaw_acceleration,
    yaw_rate,
)


def _features(states: np.ndarray) -> tuple[np.ndarray, ...]:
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
    for a, b, bound in zip(_features(cur), _features(prev), bounds, strict=False):
        ok &= np.sqrt(np.mean((a - b) ** 2, axis=1)) <= bound
    return ok.astype(np.float64)
