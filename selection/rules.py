"""Selectors with nothing learned, the controls the learned scorer is measured against: a hand-made rule
between two plans, and PDM-Closed's own rule over any candidates (the best PDMS against a forecast)."""

from __future__ import annotations

import numpy as np

from navplan.scoring.cache import proposal_scores
from navplan.selection.forecast import FORECAST_FEATURES, PROGRESS_SCALE
from navplan.selection.interaction import interaction_features_numpy


def rule_based_choice(obs: dict, endpoints: np.ndarray) -> np.ndarray:
    """Index 0 (fast) or 1 (slow) per scene by a hand-made rule on the observation: prefer a plan that
    keeps a positive clearance to every constant-velocity agent ahead (now and 1 s ahead of itself)
    and stays within 2.5 m of a lane centreline; between equals, the one reaching further along the
    route; ties go to the fast plan."""
    features = interaction_features_numpy(obs, endpoints)  # [N, 2, F]
    per_pose = features[..., :64].reshape(*features.shape[:2], 8, 8)
    safe = (per_pose[..., 0].min(-1) > 0) & (per_pose[..., 3].min(-1) > 0)
    on_lane = per_pose[..., 5].max(-1) * 10 < 2.5
    progress = features[..., 64]
    rank = 2.0 * safe + 1.0 * on_lane + 0.01 * np.tanh(progress)
    return np.where(rank[:, 1] > rank[:, 0], 1, 0)


def forecast_rule_choice(forecast: np.ndarray) -> np.ndarray:
    """Candidate index per scene by PDM-Closed's own rule: the best PDMS against the
    constant-velocity forecast (`selection.forecast` features [N, C, 6]), progress normalised
    within the scene's candidates; nothing learned."""
    names = dict(zip(FORECAST_FEATURES, np.moveaxis(forecast, -1, 0), strict=False))
    names["raw_progress"] = names.pop("progress") * PROGRESS_SCALE
    return np.array(
        [int(np.argmax(proposal_scores({k: v[i] for k, v in names.items()}, "v1"))) for i in range(len(forecast))]
    )
