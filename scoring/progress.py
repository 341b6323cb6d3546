"""EP, ego progress: box-centre progress along the centreline, normalised by the best of the
plans and the PDM-Closed reference (v1 masks numerator and normaliser; v2 only the normaliser).
"""

from __future__ import annotations

import numpy as np

from navplan.data.constants import PROGRESS_DISTANCE_THRESHOLD
from navplan.scoring.route import Centerline


def raw_progress(centerline: Centerline, centers: np.ndarray) -> np.ndarray:
    """centers [K, S, 2] -> metres from the first to the last step, clipped at 0."""
    ends = centerline.project(np.concatenate([centers[:, 0], centers[:, -1]]))
    return np.maximum(ends[len(centers) :] - ends[: len(centers)], 0.0)  # np.clip's result, without its overhead


def ego_progress(
    raw: np.ndarray, multiplier: np.ndarray, version: str, best: np.ndarray | float | None = None
) -> np.ndarray:
    """EP of plans [P] from their raw progress and multipliers, normalised by `best`: the masked
    progress of the best plan in the batch by default (PDM-Closed over its proposals), or one
    normaliser per plan (a plan scored in a pair with the PDM-Closed reference).

    v1 masks numerator and normaliser by NC * DAC; v2 masks only the normaliser (by NC * DAC * DDC *
    TLC) and clips to [0, 1]. Below 5 m of best progress EP is 1 (v1: 0 where the plan is masked)."""
    masked = raw * multiplier
    best = np.broadcast_to(np.max(masked) if best is None else best, np.shape(raw))
    safe = np.where(best > 0, best, 1.0)
    if version == "v1":
        return np.where(best > PROGRESS_DISTANCE_THRESHOLD, masked / safe, np.where(multiplier == 0.0, 0.0, 1.0))
    return np.where(best > PROGRESS_DISTANCE_THRESHOLD, np.clip(raw / safe, 0.0, 1.0), 1.0)
