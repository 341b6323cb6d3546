"""Env speed figures for `make bench`: NavsimPlan-v0 single and vector, HighwayPlan-v0, and
highway-env's own `highway-fast-v0` in the same run (the ratio is the point)."""

from __future__ import annotations

import os
import tempfile
import time

import gymnasium as gym
import numpy as np

import navplan.envs  # noqa: F401  (registers the envs)
from experiments.one_thread import THREADS
from experiments.timing import WINDOWS, median_rate
from navplan.scoring.planning.baselines import constant_velocity_plan


def single_env_rows(scenes: int = 64) -> list[dict]:
    env = gym.make("NavsimPlan-v0", config={"scene_limit": scenes, "scene_order": "cycle"}).unwrapped
    plans = {}
    for _ in range(scenes):  # warm every scene's scoring cache and observation
        env.reset()
        plans[env.scene.token] = constant_velocity_plan(env.scene).astype(np.float32)
        env.step(plans[env.scene.token])

    def episode() -> int:
        env.reset()
        env.step(plans[env.scene.token])
        return 1

    rate = round(median_rate(episode), 1)
    return [
        {
            "bench": "env",
            "env": "NavsimPlan-v0",
            "scenes": scenes,
            "threads": THREADS,
            "steps_per_s": rate,
            "windows": WINDOWS,
        }
    ]


def vector_env_rows(set_ups=((64, 64), (256, 256), (64, 1), (256, 1))) -> list[dict]:
    """Scored plans per second of the native vector env, for (envs, distinct scenes) set-ups: one env
    per scene is `NavsimPlan-v0-vector<envs>`; every env on one scene is `...-vector<envs>-1scene`."""
    return [_vector_row(num_envs, scenes) for num_envs, scenes in set_ups]


def _vector_row(num_envs: int, scenes: int) -> dict:
    vec = gym.make_vec(
        "NavsimPlan-v0",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        config={"scene_limit": scenes, "scene_order": "cycle"},
    )
    _, info = vec.reset(seed=None)
    base = np.stack(
        [constant_velocity_plan(vec.scenes.get(vec.scenes.source.index_of(t)).cache.scene) for t in info["scene_token"]]
    )
    vec.step(base.astype(np.float32))  # every scene now cached; the cycle returns the same scenes
    rng = np.random.default_rng(0)  # each step scores plans of its own, drawn before the clock starts
    pool = [(base * rng.uniform(0.6, 1.3, (num_envs, 1, 1))).astype(np.float32) for _ in range(64)]
    steps = iter(range(10**9))

    def batch() -> int:
        vec.step(pool[next(steps) % len(pool)])
        return num_envs

    name = f"NavsimPlan-v0-vector{num_envs}" + ("" if scenes == num_envs else f"-{scenes}scene")
    return {
        "bench": "env",
        "env": name,
        "num_envs": num_envs,
        "distinct_scenes": len(set(info["scene_token"])),
        "threads": THREADS,
        "steps_per_s": round(median_rate(batch), 1),
        "windows": WINDOWS,
        "unit": "scored plans per second",
    }


def highway_rows(count: int = 200) -> list[dict]:
    """HighwayPlan-v0 on `count` scenes: the first pass from `gym.make` on an empty cache (each
    scene's first episode: the shipped set opened, the scene decoded, its scoring cache and
    observation built), then warm episodes over the same scenes."""
    with tempfile.TemporaryDirectory() as cache:  # a cold cache, timed honestly
        previous = os.environ.get("NAVPLAN_CACHE_DIR")
        os.environ["NAVPLAN_CACHE_DIR"] = cache
        try:
            first = time.perf_counter()
            env = gym.make("HighwayPlan-v0", config={"scenes": f"highway-{count}"}).unwrapped
            plans = {}
            for _ in range(count):
                env.reset()
                plans[env.scene.token] = constant_velocity_plan(env.scene).astype(np.float32)
                env.step(plans[env.scene.token])
            first_seconds = time.perf_counter() - first
            first_pass = count / first_seconds
        finally:
            if previous is None:
                os.environ.pop("NAVPLAN_CACHE_DIR", None)
            else:
                os.environ["NAVPLAN_CACHE_DIR"] = previous

    def episode() -> int:
        env.reset()
        env.step(plans[env.scene.token])
        return 1

    # build_s: the first pass, from gym.make on an empty cache to the last scene's first step
    return [
        {"bench": "highway_cache", "scenes": count, "build_s": round(first_seconds, 1), "threads": THREADS},
        {
            "bench": "env",
            "env": "HighwayPlan-v0",
            "scenes": count,
            "threads": THREADS,
            "steps_per_s": round(median_rate(episode), 1),
            "windows": WINDOWS,
            "first_pass_steps_per_s": round(first_pass, 1),
        },
        highway_env_row(),
    ]


def highway_env_row() -> dict:
    import highway_env  # noqa: F401

    env = gym.make("highway-fast-v0")
    env.reset(seed=0)
    env.action_space.seed(0)

    def step() -> int:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
        return 1

    rate = round(median_rate(step), 1)
    return {
        "bench": "env",
        "env": "highway-fast-v0",
        "threads": THREADS,
        "steps_per_s": rate,
        "windows": WINDOWS,
        "actions": "random",
    }


def store_load_rows(split: str = "synthetic-val") -> list[dict]:
    """Load speed and size of a scene store holding every scene of a split and its scoring cache."""
    from navplan.evaluation.build_store import build_store
    from navplan.sources.store import load_store_entries

    with tempfile.TemporaryDirectory() as folder:
        path = build_store(split, os.path.join(folder, f"{split}.npz"), progress=False)
        load_store_entries(path)  # warm the file cache: the figure is decoding, not the disk
        start = time.perf_counter()
        scenes, _ = load_store_entries(path)
        seconds = time.perf_counter() - start
        size = os.path.getsize(path)
    return [
        {
            "bench": "store_load",
            "split": split,
            "scenes": len(scenes),
            "scenes_per_s": round(len(scenes) / seconds, 1),
            "bytes_per_scene": int(size / len(scenes)),
            "with_scoring_caches": True,
            "threads": THREADS,
        }
    ]
