"""The planning task through TorchRL's env API: a batched one-step ("bandit") `EnvBase` over the
native vector env of `NavsimPlan-v0`. Reset draws scenes (`group_size` envs per scene, as
group-relative RL needs); step scores the plans with one scorer call per distinct scene and ends
every episode. Every sub-score comes back under `("next", name)`.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from navplan.envs.navsim_plan import INFO_SCORES
from navplan.envs.navsim_vector import NavsimPlanVectorEnv
from navplan.rl.reward import RewardWeights, weighted_score
from navplan.rl.training import stream_seed


def _batched_box(box, num_envs: int) -> Bounded:
    low = torch.as_tensor(box.low, dtype=torch.float32).expand(num_envs, *box.shape).clone()
    high = torch.as_tensor(box.high, dtype=torch.float32).expand(num_envs, *box.shape).clone()
    return Bounded(low, high, shape=(num_envs, *box.shape), dtype=torch.float32)


class PlanningEnv(EnvBase):
    def __init__(
        self,
        num_envs: int,
        group_size: int = 1,
        config: dict | None = None,
        weights: RewardWeights = RewardWeights(),
        seed: int | None = None,
        resets: int = 0,
    ):
        """`seed`: reset k draws its scenes with seed + k, so a run resumed at reset k (`resets=k`)
        sees the scenes an uninterrupted run would."""
        super().__init__(batch_size=torch.Size([num_envs]))
        self.vector = NavsimPlanVectorEnv(
            num_envs, config={**(config or {}), "action_mode": "poses"}, group_size=group_size
        )
        self.version = self.vector.config.version
        self.weights = weights
        self.score_names = INFO_SCORES[self.version]
        space = self.vector.single_observation_space
        self.observation_spec = Composite(
            {key: _batched_box(box, num_envs) for key, box in space.spaces.items()},
            scene_index=Unbounded(shape=(num_envs,), dtype=torch.int64),
            shape=(num_envs,),
        )
        action = self.vector.single_action_space
        self.action_spec = _batched_box(action, num_envs)
        self.reward_spec = Unbounded(shape=(num_envs, 1), dtype=torch.float32)
        self.done_spec = Composite(
            {key: Categorical(2, shape=(num_envs, 1), dtype=torch.bool) for key in ("done", "terminated", "truncated")},
            shape=(num_envs,),
        )
        self.full_observation_spec.update(
            {name: Unbounded(shape=(num_envs,), dtype=torch.float32) for name in self.score_names}
        )
        self.seed, self.resets = seed, resets
        self.score_seconds = 0.0

    @staticmethod
    def observation_keys(observation: dict | None = None) -> tuple[str, ...]:
        from navplan.envs.observation import ObservationConfig, observation_space

        return tuple(observation_space(ObservationConfig(**(observation or {}))).spaces)

    def _obs_td(self, obs: dict[str, np.ndarray]) -> TensorDict:
        data = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items()}
        data["scene_index"] = torch.as_tensor(self.vector.current_indices, dtype=torch.int64)
        data.update({name: torch.zeros(self.batch_size) for name in self.score_names})
        return TensorDict(data, batch_size=self.batch_size)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        obs, _ = self.vector.reset(
            seed=None if self.seed is None else stream_seed(self.seed, "train_noise", self.resets)
        )
        self.resets += 1
        return self._obs_td(obs)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        plans = tensordict["action"].detach().cpu().double().numpy()
        started = time.perf_counter()
        _, info, _ = self.vector.evaluate(plans)
        self.score_seconds += time.perf_counter() - started
        reward = weighted_score(info, self.version, self.weights)
        data = {name: torch.as_tensor(info[name], dtype=torch.float32) for name in self.score_names}
        data["reward"] = torch.as_tensor(reward, dtype=torch.float32)[:, None]
        data["done"] = torch.ones(*self.batch_size, 1, dtype=torch.bool)
        data["terminated"] = torch.ones(*self.batch_size, 1, dtype=torch.bool)
        data["truncated"] = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        current = {k: tensordict[k] for k in self.vector.single_observation_space.spaces}
        data.update(current)
        data["scene_index"] = tensordict["scene_index"]
        return TensorDict(data, batch_size=self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        self.seed, self.resets = seed, 0

    @property
    def current_scenes(self):
        return self.vector.current_scenes
