"""The RL reward: PDMS (v1) or per-frame EPDMS (v2) recomposed from the sub-scores with
configurable weights (ReCogDrive trains with progress weight 10 where NAVSIM scores with 5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navplan.scoring.metric_table import aggregate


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

    def by_metric(self) -> dict[str, float]:
        """The weights by metric name, as `scoring.metric_table.aggregate` takes them."""
        return {
            "EP": self.progress,
            "TTC": self.ttc,
            "C": self.comfort,
            "LK": self.lane_keeping,
            "HC": self.history_comfort,
        }


def weighted_score(scores: dict[str, np.ndarray], version: str, weights: RewardWeights = RewardWeights()) -> np.ndarray:
    """PDMS / EPDMS (without EC) with `weights`; NAVSIM's own numbers at the default weights."""
    values = {name: np.asarray(value) for name, value in scores.items() if name != "EC"}
    return aggregate(values, version, weights.by_metric())
