"""DDC, driving direction compliance: metres driven against traffic within any 1 s window.

v2 also leaves out the steps whose box centre is inside an intersection.
"""

from __future__ import annotations

import numpy as np

from navplan.envs.constants import (
    DRIVING_DIRECTION_COMPLIANCE_M,
    DRIVING_DIRECTION_HORIZON_S,
    DRIVING_DIRECTION_VIOLATION_M,
    SIM_DT,
)


def driving_direction_compliance(centers: np.ndarray, oncoming: np.ndarray) -> np.ndarray:
    """centers [K, S, 2]; oncoming [K, S] (already without intersection steps in v2) -> DDC [K]."""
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
