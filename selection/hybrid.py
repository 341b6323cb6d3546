"""HybridDrive: run every branch, add candidates along the style axis between the first two, let
the learned trajectory scorer pick. A `Policy`, composable over any base policies."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from navplan.core.fingerprint import object_fingerprint
from navplan.data.scene import Scene
from navplan.policies.base import ObsBatch, Policy, shared_observation_config
from navplan.selection.candidates import ALPHAS, interpolate
from navplan.selection.scorer import TrajectoryScorer


def branch_plans(branches: Sequence[Policy], obs_batch: ObsBatch, scenes) -> list[np.ndarray]:
    return [np.asarray(b.plan(obs_batch, scenes if b.requires_scene else None), dtype=np.float64) for b in branches]


def hybrid_candidates(plans: list[np.ndarray], alphas=ALPHAS) -> np.ndarray:
    """[B, C, 8, 3]: interpolations between the first two branches (endpoints included), then the
    plans of any further branches."""
    out = interpolate(plans[0], plans[1], alphas) if len(plans) >= 2 else plans[0][:, None]
    extra = [p[:, None] for p in plans[2:]]
    return np.concatenate([out, *extra], axis=1) if extra else out


class HybridDrive(Policy):
    """Run every branch, add the interpolations between the first two, and drive the candidate the
    learned scorer's meta-score ranks best (`last_choice` keeps each scene's index). A `Policy` over
    any base policies; it needs the scenes when the scorer or a branch does."""

    def __init__(self, branches: Sequence[Policy], scorer: TrajectoryScorer, alphas=ALPHAS, name: str = "hybriddrive"):
        if len(branches) < 1:
            raise ValueError("HybridDrive needs at least one branch")
        self.branches, self.scorer, self.alphas, self.name = list(branches), scorer, tuple(alphas), name
        self.requires_scene = scorer.requires_scene or any(b.requires_scene for b in self.branches)
        self.observation_config = shared_observation_config([*self.branches, scorer])
        self.last_choice: np.ndarray | None = None

    def fingerprint(self) -> dict:
        return {
            "class": "HybridDrive",
            "branches": [b.fingerprint() for b in self.branches],
            "scorer": object_fingerprint(self.scorer),
            "alphas": list(self.alphas),
        }

    def select(self, obs_batch: ObsBatch, candidates: np.ndarray, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        meta = self.scorer.score(obs_batch, candidates, scenes if self.scorer.requires_scene else None)["meta"]
        self.last_choice = np.argmax(meta, axis=1)
        return candidates[np.arange(len(candidates)), self.last_choice]

    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        return self.select(
            obs_batch, hybrid_candidates(branch_plans(self.branches, obs_batch, scenes), self.alphas), scenes
        )
