"""NAVSIM's `BatchIDMPolicy.propagate`: one explicit-Euler IDM step along a path, batched."""

from __future__ import annotations

import numpy as np

from navplan.data.constants import (
    PDM_ACCEL_MAX,
    PDM_DECEL_MAX,
    PDM_HEADWAY,
    PDM_IDM_EXPONENT,
    PDM_MIN_GAP,
)


def idm_step(progress, velocity, lead_progress, lead_velocity, lead_rear, target_velocity, dt):
    """All arguments [P]; returns (next progress, next velocity)."""
    s_star = (
        PDM_MIN_GAP
        + velocity * PDM_HEADWAY
        + (velocity * (velocity - lead_velocity)) / (2 * np.sqrt(PDM_ACCEL_MAX * PDM_DECEL_MAX))
    )
    s_alpha = np.maximum(lead_progress - progress - lead_rear, PDM_MIN_GAP)
    accel = PDM_ACCEL_MAX * (1 - (velocity / target_velocity) ** PDM_IDM_EXPONENT - (s_star / s_alpha) ** 2)
    accel = np.clip(accel, -PDM_DECEL_MAX, PDM_ACCEL_MAX)
    return progress + dt * velocity, velocity + dt * accel
