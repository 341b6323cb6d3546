"""DualDrive: the fast branch by default; the slow branch (and HybridDrive's selection over the 11
candidates) only where the scorer's meta-score of the fast plan is below gamma. Counts slow calls
and times each path (median over calls, after the first)."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from navplan.data.scene import Scene
from navplan.policies.base import ObsBatch, Policy
from navplan.selection.candidates import ALPHAS
from navplan.selection.hybrid import HybridDrive, hybrid_candidates
from navplan.selection.scorer import TrajectoryScorer


class DualDrive(Policy):
    """Plan with the fast branch; where the scorer's meta-score of that plan is below `gamma`, run
    the slow branch too and drive HybridDrive's choice among both (the interpolations included). The
    slow branch runs only on the scenes that need it (`last_fallback` marks them), which is the point: its
    cost is paid where the fast plan looks unsafe. A `Policy` over any two base policies."""

    def __init__(
        self, fast: Policy, slow: Policy, scorer: TrajectoryScorer, gamma: float, alphas=ALPHAS, name: str = "dualdrive"
    ):
        self.fast, self.slow, self.scorer, self.gamma, self.name = fast, slow, scorer, float(gamma), name
        self.hybrid = HybridDrive([fast, slow], scorer, alphas)
        self.requires_scene = scorer.requires_scene or fast.requires_scene or slow.requires_scene
        self.observation_config = self.hybrid.observation_config
        self.calls = 0
        self.slow_calls = 0
        self.fast_seconds: list[float] = []
        self.slow_seconds: list[float] = []

    def fingerprint(self) -> dict:
        return {"class": "DualDrive", "hybrid": self.hybrid.fingerprint(), "gamma": self.gamma}

    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        start = time.perf_counter()
        fast = np.asarray(self.fast.plan(obs_batch, scenes if self.fast.requires_scene else None), dtype=np.float64)
        meta = self.scorer.score(obs_batch, fast[:, None], scenes if self.scorer.requires_scene else None)["meta"][:, 0]
        fast_done = time.perf_counter()
        out = fast.copy()
        fallback = np.flatnonzero(meta < self.gamma)
        self.calls += len(fast)
        if len(fallback):
            sub = {k: v[fallback] for k, v in obs_batch.items()}
            sub_scenes = None if scenes is None else [scenes[i] for i in fallback]
            slow = np.asarray(self.slow.plan(sub, sub_scenes if self.slow.requires_scene else None), dtype=np.float64)
            out[fallback] = self.hybrid.select(
                sub, hybrid_candidates([fast[fallback], slow], self.hybrid.alphas), sub_scenes
            )
            self.slow_calls += len(fallback)
        end = time.perf_counter()
        per = (fast_done - start) / len(fast)
        self.fast_seconds.extend([per] * (len(fast) - len(fallback)))
        if len(fallback):
            self.slow_seconds.extend([per + (end - fast_done) / len(fallback)] * len(fallback))
        self.last_fallback = fallback
        return out

    @property
    def slow_share(self) -> float:
        return self.slow_calls / self.calls if self.calls else 0.0

    def latency_ms(self) -> dict[str, float]:
        """Median per-scene latency of each path and the mean over all scenes so far."""
        fast = self.fast_seconds[1:] or self.fast_seconds
        slow = self.slow_seconds[1:] or self.slow_seconds
        every = self.fast_seconds + self.slow_seconds
        return {
            "fast_ms": 1000 * float(np.median(fast)) if fast else float("nan"),
            "slow_ms": 1000 * float(np.median(slow)) if slow else float("nan"),
            "mean_ms": 1000 * float(np.mean(every)) if every else float("nan"),
        }
