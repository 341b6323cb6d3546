"""NAVSIM v2's two-stage EPDMS aggregation (`scene_aggregator.py`), as a pure function.

Stage one scores the real frames (now and the previous frame); stage two scores synthetic
follow-up scenes that start where pre-rendered 4 s plans ended. Each follow-up is weighted by how
close its start is to where the agent's stage-one plan ended: w_i = exp(-d_i^2 / (2 sigma^2)),
normalised, uniform when every weight vanishes. Reactive (IDM) background traffic, which the
official two-stage script uses, is outside this project's scope.
"""

from __future__ import annotations

import numpy as np

from navplan.envs.constants import TWO_STAGE_SIGMA_SQ


def follow_up_weights(
    planned_end_xy: np.ndarray, follow_up_starts_xy: np.ndarray, sigma_sq: float = TWO_STAGE_SIGMA_SQ
) -> np.ndarray:
    """Gaussian weights [n] of follow-ups starting at [n, 2] against the planned end [2]."""
    d2 = np.sum((np.asarray(follow_up_starts_xy, float) - np.asarray(planned_end_xy, float)[None]) ** 2, axis=1)
    weights = np.exp(-d2 / (2.0 * sigma_sq))
    total = weights.sum()
    if not np.isfinite(total) or total < 1e-12:
        return np.full(len(d2), 1.0 / len(d2))
    return weights / total


def two_stage_score(
    stage_one_now: float,
    stage_one_prev: float,
    stage_two_now: np.ndarray,
    stage_two_prev: np.ndarray,
    weights_now: np.ndarray,
    weights_prev: np.ndarray,
) -> float:
    """(S1(now) * sum_i w_i S2(now_i) + S1(prev) * sum_j w_j S2(prev_j)) / 2 for one mapping.

    The same formula applies to every sub-score column; the benchmark score is the mean over
    mappings."""
    g1 = stage_one_now * float(np.dot(weights_now, stage_two_now))
    g2 = stage_one_prev * float(np.dot(weights_prev, stage_two_prev))
    return (g1 + g2) / 2.0
