"""The action: a plan of 8 ego-frame poses (x, y, heading) at 0.5 s, as a bounded box.

`poses` mode: `Box((8, 3))` in metres and radians. `flat_normalized` mode: `Box(-1, 1, (24,))`
mapped linearly onto the same bounds (for SB3 and CleanRL-style code that wants a flat unit box).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from navplan.core.arrays import real_array
from navplan.data.constants import PLAN_POSES
from navplan.data.geometry import wrap_angle

ACTION_MODES = ("poses", "flat_normalized")
PLAN_LOW = np.array([-50.0, -100.0, -np.pi])  # x, y, heading
PLAN_HIGH = np.array([150.0, 100.0, np.pi])


def plan_action_space(mode: str) -> spaces.Box:
    if mode == "poses":
        low = np.broadcast_to(PLAN_LOW, (PLAN_POSES, 3)).astype(np.float32)
        high = np.broadcast_to(PLAN_HIGH, (PLAN_POSES, 3)).astype(np.float32)
        return spaces.Box(low, high, (PLAN_POSES, 3), np.float32)
    if mode == "flat_normalized":
        return spaces.Box(-1.0, 1.0, (PLAN_POSES * 3,), np.float32)
    raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {mode!r}")


def action_to_plans(action, mode: str, batch: bool = False) -> np.ndarray:
    """Validate actions and return float64 plans: [8, 3], or [B, 8, 3] when `batch`.

    Raises ValueError naming the problem (type, shape, NaN / inf, a coordinate out of bounds).
    Headings are wrapped onto [-pi, pi] (an angle, not a clip); x and y must lie in the bounds.
    """
    array = real_array(action, "action")
    per_item = (PLAN_POSES, 3) if mode == "poses" else (PLAN_POSES * 3,)
    expected = ("B",) + per_item if batch else per_item
    if array.shape[batch:] != per_item or (batch and array.ndim != len(per_item) + 1):
        raise ValueError(f"action must have shape {expected} in {mode!r} mode, got {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(f"action has a non-finite value (NaN or inf) at index {bad}")
    if mode == "flat_normalized":
        if np.any(np.abs(array) > 1.0 + 1e-6):
            bad = tuple(int(i) for i in np.argwhere(np.abs(array) > 1.0 + 1e-6)[0])
            raise ValueError(f"flat_normalized action must lie in [-1, 1]; index {bad} is {array[bad]:.4g}")
        unit = np.clip(array, -1.0, 1.0).reshape(array.shape[:-1] + (PLAN_POSES, 3))
        return PLAN_LOW + (unit + 1.0) * 0.5 * (PLAN_HIGH - PLAN_LOW)
    plans = array.copy()
    plans[..., 2] = wrap_angle(plans[..., 2])
    outside = (plans[..., :2] < PLAN_LOW[:2]) | (plans[..., :2] > PLAN_HIGH[:2])
    if np.any(outside):
        bad = tuple(int(i) for i in np.argwhere(outside)[0])
        axis = "xy"[bad[-1]]
        raise ValueError(
            f"plan {axis} = {plans[bad]:.4g} m at index {bad} is outside [{PLAN_LOW[bad[-1]]:g}, "
            f"{PLAN_HIGH[bad[-1]]:g}]"
        )
    return plans


def plans_to_action(plans: np.ndarray, mode: str) -> np.ndarray:
    """The inverse map: plans [..., 8, 3] -> actions of `mode` (float32, clipped into the box)."""
    plans = np.asarray(plans, dtype=np.float64)
    clipped = np.clip(plans, PLAN_LOW, PLAN_HIGH)
    if mode == "poses":
        return clipped.astype(np.float32)
    unit = 2.0 * (clipped - PLAN_LOW) / (PLAN_HIGH - PLAN_LOW) - 1.0
    return unit.reshape(plans.shape[:-2] + (PLAN_POSES * 3,)).astype(np.float32)
