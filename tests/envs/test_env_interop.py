"""The envs under TorchRL's env API and Stable-Baselines3, as users wrap them."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import navplan.envs  # noqa: F401

pytest.importorskip("torchrl", reason="torchrl is part of the test extras")
HIGHWAY = {"scenes": "highway-24"}


@pytest.mark.parametrize(
    "name,config",
    [
        ("NavsimPlan-v0", {"scene_limit": 8}),
        ("NavsimPlan-v0", {"scene_limit": 8, "version": "v2", "observation": {"bev": True}}),
        ("HighwayPlan-v0", {**HIGHWAY, "action_mode": "flat_normalized"}),
    ],
)
def test_torchrl_gymenv_wraps_the_env_and_specs_check(name, config):
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv(name, config=config)
    check_env_specs(env, seed=0)
    rollout = env.rollout(2, break_when_any_done=False)
    assert rollout["next", "done"].all()
    assert (0 <= rollout["next", "reward"]).all() and (rollout["next", "reward"] <= 1).all()


@pytest.mark.filterwarnings("ignore:.*(unconventional shape|is an image|minimal resolution).*:UserWarning")
def test_sb3_check_env_passes_in_flat_mode():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("HighwayPlan-v0", config={**HIGHWAY, "action_mode": "flat_normalized"})
    check_env(env)  # the Dict observation as is (SB3 only advises flattening)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.wrappers.FlattenObservation(env))


def test_sb3_ppo_smoke_run_on_highway_plan():
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    env = gym.wrappers.FlattenObservation(
        gym.make("HighwayPlan-v0", config={**HIGHWAY, "action_mode": "flat_normalized"})
    )
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default logger makes a folder under /tmp
    model.learn(total_timesteps=256)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (24,) and np.all(np.abs(action) <= 1)
