"""DDC, driving direction compliance: metres driven against traffic within any 1 s window.

v2 also leaves out the steps whose box centre is inside an intersection.
"""

from __future__ import annotations

import numba
import numpy as np

from navplan.data.constants import (
    DRIVING_DIRECTION_COMPLIANCE_M,
    DRIVING_DIRECTION_HORIZON_S,
    DRIVING_DIRECTION_VIOLATION_M,
    SIM_DT,
)


def driving_direction_compliance(centers: np.ndarray, oncoming: np.ndarray) -> np.ndarray:
    """centers [K, S, 2]; oncoming [K, S] (already without intersection steps in v2) -> DDC [K]."""
    return _compliance(
        np.ascontiguousarray(centers, dtype=np.float64),
        np.ascontiguousarray(oncoming),
        int(DRIVING_DIRECTION_HORIZON_S / SIM_DT),
        DRIVING_DIRECTION_COMPLIANCE_M,
        DRIVING_DIRECTION_VIOLATION_M,
    )


@numba.njit(cache=True)
def _compliance(centers, oncoming, horizon, compliance_m, violation_m):
    """Per plan: the cumulative oncoming distance, its largest rise over any window of `horizon`
    steps, then 1, 0.5 or 0 (upstream's cumsum-and-difference, in the same order)."""
    k, s = oncoming.shape
    out = np.empty(k)
    cumulative = np.zeros(s + 1)
    for p in range(k):
        for t in range(s):
            step = 0.0
            if t > 0 and oncoming[p, t]:
                dx, dy = centers[p, t, 0] - centers[p, t - 1, 0], centers[p, t, 1] - centers[p, t - 1, 1]
                step = np.sqrt(dx * dx + dy * dy)
            cumulative[t + 1] = cumulative[t] + step
        worst = -np.inf
        for t in range(s):
            worst = max(worst, cumulative[t + 1] - cumulative[max(0, t - horizon)])
        out[p] = 1.0 if worst < compliance_m else (0.5 if worst < violation_m else 0.0)
    return out
