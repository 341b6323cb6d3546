"""DAC, drivable area compliance: 0 if any corner leaves the drivable area at any step."""

from __future__ import annotations

import numpy as np


def drivable_area_compliance(non_drivable: np.ndarray) -> np.ndarray:
    """non_drivable [K, S] -> DAC [K] in {0, 1}."""
    return np.where(non_drivable.any(axis=-1), 0.0, 1.0)
