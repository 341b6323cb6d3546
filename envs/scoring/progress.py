"""EP, ego progress: box-centre progress along the centreline, normalised by the best of the
plans and the PDM-Closed reference (v1 masks numerator and normaliser; v2 only the normaliser).
"""

from __future__ import annotations

import numpy as np

from navplan.envs.constants import PROGRESS_DISTANCE_THRESHOLD
from navplan.envs.scoring.route import Centerline


def raw_progress(centerline: Centerline, centers: np.ndarray) -> np.ndarray:
    """centers [K, S, 2] -> metres from the first to the last step, clipped at 0."""
    start = centerline.project(centers[:, 0])
    end = centerline.project(centers[:, -1])
    return np.clip(end - start, 0.0, None)


def ego_progress_v1(raw: np.ndarray, multiplier: np.ndarray) -> np.ndarray:
    """raw, multiplier [P] over the batch {reference, plans}; NC * DAC masks both sides."""
    masked = raw * multiplier
    best = np.max(masked)
    if best > PROGRESS_DISTANCE_THRESHOLD:
        return masked / best
    return np.where(multiplier == 0.0, 0.0, 1.0)


def ego_progress_v2(raw: np.ndarray, multiplier: np.ndarray) -> np.ndarray:
    """v2: normaliser masked by NC * DAC * DDC * TLC, numerator unmasked, clipped to [0, 1]."""
    best = np.max(raw * multiplier)
    if best > PROGRESS_DISTANCE_THRESHOLD:
        return np.clip(raw / best, 0.0, 1.0)
    return np.ones(len(raw))
