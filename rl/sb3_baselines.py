"""Stable-Baselines3 PPO baselines on the same envs, flat mode: the normalised flat action
(`action_mode="flat_normalized"`) and the flattened Dict observation. A second backend behind the
same gymnasium env, independent of TorchRL (SB3 cannot express a diffusion-chain policy)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import navplan.envs  # noqa: F401  (registers the envs)
from navplan.core.atomic import write_json


@dataclass(frozen=True)
class SB3Config:
    env: str = "HighwayPlan-v0"
    """"HighwayPlan-v0" or "NavsimPlan-v0"."""
    scenes: str | None = None
    """Scene source for the env (default: the env's own)."""
    version: str = "v1"
    total_timesteps: int = 20_000
    n_steps: int = 256
    batch_size: int = 64
    learning_rate: float = 3e-4
    seed: int = 0
    eval_episodes: int = 100
    out: str = "results/sb3/highway"


def make_flat_env(config: SB3Config) -> gym.Env:
    env_config = {"action_mode": "flat_normalized", "version": config.version}
    if config.scenes is not None:
        env_config["scenes"] = config.scenes
    return gym.wrappers.FlattenObservation(gym.make(config.env, config=env_config))


def train_ppo(config: SB3Config) -> dict:
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    env = make_flat_env(config)
    out = Path(config.out)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        learning_rate=config.learning_rate,
        seed=config.seed,
        device="cpu",
        verbose=0,
    )
    # progress.csv in the run's folder (SB3's default is a new folder under /tmp)
    model.set_logger(configure(str(out), ["csv"]))
    model.learn(total_timesteps=config.total_timesteps)
    rewards = []
    obs, _ = env.reset(seed=config.seed + 10_000)
    for _ in range(config.eval_episodes):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, _, _, _ = env.step(action)
        rewards.append(reward)
        obs, _ = env.reset()
    model.save(out / "ppo")
    summary = {
        "env": config.env,
        "timesteps": config.total_timesteps,
        "eval_mean_reward": float(np.mean(rewards)),
        "config": asdict(config),
    }
    write_json(out / "summary.json", summary)
    return summary
