"""The `Policy` contract every planner, wrapper and oracle follows (NAVSIM's agent interface,
batched): `plan(obs_batch, scenes=None) -> plans [B, 8, 3]` in the ego frame at 0.5 s.

`obs_batch` is the env's Dict observation with a leading batch axis (what a vector env returns,
or `stack_observations([obs, ...])`). A policy that needs the true scene (log replay, PDM-Closed,
oracles) says so with `requires_scene = True`, as NAVSIM agents do, and then gets `scenes`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Optional, Sequence

import numpy as np

from navplan.envs.constants import PLAN_POSES
from navplan.envs.scene import Scene

ObsBatch = dict[str, np.ndarray]


class Policy(ABC):
    name: str = "policy"
    requires_scene: bool = False

    @abstractmethod
    def plan(self, obs_batch: ObsBatch, scenes: Optional[Sequence[Scene]] = None) -> np.ndarray:
        """Plans [B, 8, 3] (x, y, heading; ego frame; 0.5 s apart)."""

    def plan_one(self, obs: ObsBatch, scene: Optional[Scene] = None) -> np.ndarray:
        """One unbatched observation -> one plan [8, 3]."""
        return self.plan(stack_observations([obs]), None if scene is None else [scene])[0]

    def plan_in_batches(self, obs_batch: ObsBatch, scenes: Optional[Sequence[Scene]] = None, batch: int = 64, **options) -> np.ndarray:
        """Plans for a whole split's stacked observations, `batch` scenes at a time (memory stays
        flat however many scenes); `options` go to `plan` (e.g. a diffusion planner's eta, seed)."""
        size = batch_size(obs_batch)
        return np.concatenate([self.plan({k: v[i:i + batch] for k, v in obs_batch.items()}, None if scenes is None else scenes[i:i + batch], **options)
                               for i in range(0, size, batch)])

    def _scenes(self, obs_batch: ObsBatch, scenes: Optional[Sequence[Scene]]) -> Sequence[Scene]:
        size = batch_size(obs_batch)
        if scenes is None or len(scenes) != size:
            raise ValueError(f"{self.name} needs the true scene of each of the {size} observations (requires_scene = True)")
        return scenes


def batch_size(obs_batch: ObsBatch) -> int:
    try:
        return int(len(obs_batch["ego_status"]))
    except (KeyError, TypeError):
        raise ValueError("obs_batch must be the env's Dict observation with a batch axis (key 'ego_status' [B, 8])") from None


def stack_observations(observations: Sequence[ObsBatch]) -> ObsBatch:
    """[obs, ...] -> the batched Dict observation."""
    if not observations:
        raise ValueError("no observations to stack")
    return {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}


def check_plans_shape(plans: np.ndarray, batch: int, who: str) -> np.ndarray:
    plans = np.asarray(plans, dtype=np.float64)
    if plans.shape != (batch, PLAN_POSES, 3):
        raise ValueError(f"{who} returned plans of shape {plans.shape}, expected {(batch, PLAN_POSES, 3)}")
    return plans
