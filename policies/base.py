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

import dataclasses
import hashlib
import inspect
import math
from abc import ABC, abstractmethod
from typing import Any, Callable, Optional, Sequence

import numpy as np

from navplan.envs.constants import PLAN_POSES
from navplan.envs.observation import ObservationConfig
from navplan.envs.scene import Scene

ObsBatch = dict[str, np.ndarray]


class Policy(ABC):
    name: str = "policy"
    requires_scene: bool = False
    observation_config: Optional[ObservationConfig] = None
    """The observation the policy reads; None: the env's default (`ObservationConfig()`)."""

    def fingerprint(self) -> dict:
        """What this policy is: its class and a digest of its state (override for a cheaper or
        steadier one, e.g. the hash of saved weights)."""
        return {"class": qualified_name(type(self)), "state": state_fingerprint(vars(self))}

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


class CallablePolicy(Policy):
    """Any callable `obs_batch -> plans [B, 8, 3]` as a `Policy` (it sees no true scene)."""

    def __init__(self, function: Callable[[ObsBatch], Any], name: Optional[str] = None):
        if not callable(function):
            raise TypeError(f"a policy must be a Policy or a callable obs_batch -> plans [B, 8, 3], got {type(function).__name__}")
        self.function = function
        self.name = name or getattr(function, "__name__", type(function).__name__)

    def plan(self, obs_batch: ObsBatch, scenes: Optional[Sequence[Scene]] = None) -> np.ndarray:
        return check_plans_shape(self.function(obs_batch), batch_size(obs_batch), self.name)

    def fingerprint(self) -> dict:
        return {"callable": state_fingerprint(self.function)}


def shared_observation_config(parts: Sequence[Any]) -> Optional[ObservationConfig]:
    """The one observation every part (policies, a scorer) can be given: the config the parts that
    name one agree on, None if none does; parts that need different ones are refused by name."""
    named = {repr(c): (getattr(p, "name", type(p).__name__), c) for p in parts if (c := getattr(p, "observation_config", None)) is not None}
    if len(named) > 1:
        raise ValueError("the parts need different observations: " + "; ".join(f"{who}: {config}" for who, config in named.values()))
    return next(iter(named.values()))[1] if named else None


def qualified_name(kind: type) -> str:
    return f"{kind.__module__}.{kind.__qualname__}"


def state_fingerprint(value: Any, depth: int = 0) -> Any:
    """A JSON-able digest of an object's state: arrays and torch modules by the hash of their
    bytes, functions by their code, policies by their own `fingerprint()`, other objects by their
    class and attributes (4 levels deep)."""
    if isinstance(value, Policy) and depth > 0:
        return value.fingerprint()
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, np.ndarray):
        return {"array": f"{value.dtype.str}{value.shape}", "sha256": hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest()}
    if callable(getattr(value, "state_dict", None)):  # a torch module (or anything with a state dict)
        return {"class": qualified_name(type(value)), "config": state_fingerprint(getattr(value, "config", None), depth + 1),
                "weights_sha256": weights_digest(value.state_dict())}
    if isinstance(value, dict):
        return {str(k): state_fingerprint(v, depth + 1) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [state_fingerprint(v, depth + 1) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"class": qualified_name(type(value)), **{f.name: state_fingerprint(getattr(value, f.name), depth + 1) for f in dataclasses.fields(value)}}
    if inspect.isfunction(value) or inspect.ismethod(value):
        function = value.__func__ if inspect.ismethod(value) else value
        code = function.__code__
        return {"function": f"{function.__module__}.{function.__qualname__}",
                "code_sha256": hashlib.sha256(code.co_code + repr(code.co_consts).encode()).hexdigest()}
    if isinstance(value, type):
        return qualified_name(value)
    if depth < 4 and hasattr(value, "__dict__"):
        return {"class": qualified_name(type(value)), "state": state_fingerprint(vars(value), depth + 1)}
    return qualified_name(type(value))


def weights_digest(state: dict) -> str:
    """SHA-256 over a state dict's tensors (name, dtype, shape, bytes), in name order."""
    hasher = hashlib.sha256()
    for key in sorted(state):
        tensor = state[key].detach().cpu().contiguous()
        hasher.update(f"{key}{tensor.dtype}{tuple(tensor.shape)}".encode())
        hasher.update(tensor.numpy().tobytes())
    return hasher.hexdigest()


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
