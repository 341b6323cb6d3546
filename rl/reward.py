"""The RL reward: PDMS (v1) or per-frame EPDMS (v2) recomposed from the sub-scores with
configurable weights (ReCogDrive trains with progress weight 10 where NAVSIM scores with 5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the weighted mean inside PDMS / EPDMS; the multipliers (NC, DAC, DDC, TLC) stay."""

    progress: float = 5.0
    ttc: float = 5.0
    comfort: float = 2.0
    """v1's C."""
    lane_keeping: float = 2.0
    """v2's LK."""
    history_comfort: float = 2.0
    """v2's HC."""


def weighted_score(scores: dict[str, np.ndarray], version: str, weights: RewardWeights = RewardWeights()) -> np.ndarray:
    """PDMS / EPDMS (without EC) with `weights`; NAVSIM's own numbers at the default weights."""
    if version == "v1":
        multiplier = scores["NC"] * scores["DAC"]
        terms = [(weights.progress, "EP"), (weights.ttc, "TTC"), (weights.comfort, "C")]
    else:
        multiplier = scores["NC"] * scores["DAC"] * scores["DDC"] * scores["TLC"]
        terms = [(weights.progress, "EP"), (weights.ttc, "TTC"), (weights.lane_keeping, "LK"), (weights.history_comfort, "HC")]
    total = sum(w for w, _ in terms)
    return multiplier * sum(w * np.asarray(scores[name]) for w, name in terms) / total
