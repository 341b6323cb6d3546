"""Best-of-n oracles: the candidate the true PDM scorer rates highest (an upper bound for any
selector over the same candidates). Needs the true scenes."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from navplan.data.scene import Scene
from navplan.policies.base import ObsBatch, Policy
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score_many


def oracle_select(
    scenes: Sequence[Scene | ScoringCache], candidates: np.ndarray, version: str = "v1"
) -> tuple[np.ndarray, np.ndarray]:
    """(best plans [B, 8, 3], their true scores [B]) among candidates [B, C, 8, 3]."""
    results = score_many(list(zip(scenes, candidates, strict=False)), version)
    rewards = np.stack([r.reward for r in results])  # [B, C]
    best = np.argmax(rewards, axis=1)
    return candidates[np.arange(len(candidates)), best], rewards[np.arange(len(candidates)), best]


class BestOfN(Policy):
    """Best of the candidates that `candidates(obs_batch, scenes) -> [B, C, 8, 3]` proposes."""

    requires_scene = True

    def __init__(
        self, candidates: Callable[[ObsBatch, Sequence[Scene]], np.ndarray], version: str = "v1", name: str = "oracle"
    ):
        self.candidates, self.version, self.name = candidates, version, name

    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        scenes = self._scenes(obs_batch, scenes)
        return oracle_select(scenes, np.asarray(self.candidates(obs_batch, scenes), dtype=np.float64), self.version)[0]
