"""The `Policy` contract every planner, wrapper and oracle follows (NAVSIM's agent interface,
batched): `plan(obs_batch, scenes=None) -> plans [B, 8, 3]` in the ego frame at 0.5 s.

`obs_batch` is the env's Dict observation with a leading batch axis (what a vector env returns,
or `stack_observations([obs, ...])`). A policy that needs the true scene (log replay, PDM-Closed,
oracles) says so with `requires_scene = True`, as NAVSIM agents do, and then gets `scenes`. One
that needs more than the env's default observation (a BEV raster, cached features) says which in
`observation_config`. `fingerprint()` names what the policy is (its class and state, weights by
their hash), so a benchmark never resumes another policy's results.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from navplan.core.fingerprint import object_fingerprint
from navplan.data.constants import PLAN_POSES
from navplan.data.scene import Scene
from navplan.envs.observation import ObservationConfig

ObsBatch = dict[str, np.ndarray]


class Policy(ABC):
    name: str = "policy"
    requires_scene: bool = False
    observation_config: ObservationConfig | None = None
    """The observation the policy reads; None: the env's default (`ObservationConfig()`)."""

    def fingerprint(self) -> dict:
        """What this policy is: its class (with its code, where it is the user's) and a digest of its
        attributes (`core.fingerprint.object_fingerprint`). Override it for a steadier one where
        the attributes hold run-time state (counters, caches) or random draws."""
        return {**object_fingerprint(type(self)), "state": object_fingerprint(vars(self), depth=1)}

    @abstractmethod
    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        """Plans [B, 8, 3] (x, y, heading; ego frame; 0.5 s apart)."""

    def plan_one(self, obs: ObsBatch, scene: Scene | None = None) -> np.ndarray:
        """One unbatched observation -> one plan [8, 3]."""
        return self.plan(stack_observations([obs]), None if scene is None else [scene])[0]

    def plan_in_batches(
        self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None, batch: int = 64, **options
    ) -> np.ndarray:
        """Plans for a whole split's stacked observations, `batch` scenes at a time (memory stays
        flat however many scenes); `options` go to `plan` (e.g. a diffusion planner's eta, seed)."""
        size = batch_size(obs_batch)
        return np.concatenate(
            [
                self.plan(
                    {k: v[i : i + batch] for k, v in obs_batch.items()},
                    None if scenes is None else scenes[i : i + batch],
                    **options,
                )
                for i in range(0, size, batch)
            ]
        )

    def _scenes(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None) -> Sequence[Scene]:
        size = batch_size(obs_batch)
        if scenes is None or len(scenes) != size:
            raise ValueError(
                f"{self.name} needs the true scene of each of the {size} observations (requires_scene = True)"
            )
        return scenes


class CallablePolicy(Policy):
    """Any callable `obs_batch -> plans [B, 8, 3]` as a `Policy` (it sees no true scene)."""

    def __init__(self, function: Callable[[ObsBatch], Any], name: str | None = None):
        if not callable(function):
            raise ValueError(
                f"a policy must be a Policy or a callable obs_batch -> plans [B, 8, 3], got {type(function).__name__}"
            )
        self.function = function
        self.name = name or getattr(function, "__name__", type(function).__name__)
        # a callable object may ask for its observation
        self.observation_config = getattr(function, "observation_config", None)

    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        return check_plans_shape(self.function(obs_batch), batch_size(obs_batch), self.name)

    def fingerprint(self) -> dict:
        return {
            "callable": object_fingerprint(self.function, depth=1)
        }  # depth 1: a callable object's own fingerprint() counts


def shared_observation_config(parts: Sequence[Any]) -> ObservationConfig | None:
    """The one observation every part (policies, a scorer) can be given: the config the parts that
    name one agree on, None if none does; parts that need different ones are refused by name."""
    named = {
        repr(c): (getattr(p, "name", type(p).__name__), c)
        for p in parts
        if (c := getattr(p, "observation_config", None)) is not None
    }
    if len(named) > 1:
        raise ValueError(
            "the parts need different observations: " + "; ".join(f"{who}: {config}" for who, config in named.values())
        )
    return next(iter(named.values()))[1] if named else None


def batch_size(obs_batch: ObsBatch) -> int:
    try:
        return int(len(obs_batch["ego_status"]))
    except (KeyError, TypeError):
        raise ValueError(
            "obs_batch must be the env's Dict observation with a batch axis (key 'ego_status' [B, 8])"
        ) from None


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
