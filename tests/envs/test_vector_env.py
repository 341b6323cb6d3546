"""The native vector env, gymnasium's Sync/Async vector envs, and multi-scene scoring."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

import navplan.envs  # noqa: F401
from navplan.data.synthetic import generate_scene
from navplan.scoring.planning.baselines import constant_velocity_plan
from navplan.scoring.scorer import score, score_many


def _plans_for(tokens):
    return np.stack(
        [constant_velocity_plan(generate_scene("synthetic-train", int(t.rsplit("-", 1)[1]))) for t in tokens]
    ).astype(np.float32)


def test_native_vector_env_matches_the_single_env_scene_by_scene():
    vec = gym.make_vec("NavsimPlan-v0", num_envs=6, vectorization_mode="vector_entry_point", config={"version": "v2"})
    _, info = vec.reset(seed=0)
    tokens = list(info["scene_token"])
    plans = _plans_for(tokens)
    _, rewards, terminated, truncated, info = vec.step(plans)
    assert terminated.all() and not truncated.any()
    assert list(info["final_info"]["scene_token"]) == tokens
    single = gym.make("NavsimPlan-v0", config={"version": "v2"}).unwrapped
    for token, plan, reward in zip(tokens, plans, rewards, strict=False):
        single.reset(options={"scene_token": token})
        assert single.step(plan)[1] == reward
    assert info["final_obs"][0]["ego_status"].shape == (8,)


def test_envs_sharing_scenes_in_any_order_get_each_plans_own_score():
    # scenes repeat at non-adjacent envs: the batch groups them and scatters the scores back
    vec = gym.make_vec("NavsimPlan-v0", num_envs=6, vectorization_mode="vector_entry_point")
    tokens = ["synthetic-train-00003", "synthetic-train-00009", "synthetic-train-00003"] * 2
    vec.reset(options={"scene_tokens": tokens})
    plans = _plans_for(tokens) * np.linspace(0.6, 1.2, 6)[:, None, None].astype(np.float32)
    _, rewards, _, _, info = vec.step(plans)
    single = gym.make("NavsimPlan-v0").unwrapped
    for i, (token, plan) in enumerate(zip(tokens, plans, strict=True)):
        single.reset(options={"scene_token": token})
        _, reward, _, _, step_info = single.step(plan)
        assert reward == rewards[i] and step_info["NC"] == info["final_info"]["NC"][i]


def test_reset_takes_scene_tokens_so_a_group_shares_a_scene():
    vec = gym.make_vec("NavsimPlan-v0", num_envs=4, vectorization_mode="vector_entry_point")
    tokens = ["synthetic-train-00007"] * 4
    obs, info = vec.reset(options={"scene_tokens": tokens})
    assert list(info["scene_token"]) == tokens
    assert all(np.array_equal(obs["agents"][0], obs["agents"][i]) for i in range(4))
    with pytest.raises(ValueError, match="one token per env"):
        vec.reset(options={"scene_tokens": tokens[:3]})


def test_group_size_repeats_each_drawn_scene_through_autoresets():
    vec = gym.make_vec("NavsimPlan-v0", num_envs=6, vectorization_mode="vector_entry_point", group_size=3)
    _, info = vec.reset(seed=1)
    for _ in range(2):
        tokens = list(info["scene_token"])
        assert len(set(tokens[:3])) == 1 and len(set(tokens[3:])) == 1
        _, _, _, _, info = vec.step(_plans_for(tokens))


def test_vector_env_rejects_a_wrong_batch_and_stays_usable():
    vec = gym.make_vec("NavsimPlan-v0", num_envs=2, vectorization_mode="vector_entry_point")
    _, info = vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 7, 3)))
    with pytest.raises(ValueError, match="one plan per env"):
        vec.step(np.zeros((3, 8, 3)))
    rewards = vec.step(_plans_for(info["scene_token"]))[1]
    assert rewards.shape == (2,)


@pytest.mark.parametrize("vector_class", [SyncVectorEnv, AsyncVectorEnv])
def test_gymnasium_vector_envs_with_same_step_autoreset(vector_class):
    fns = [lambda: gym.make("navplan.envs:NavsimPlan-v0", config={"scene_limit": 8}) for _ in range(2)]
    vec = vector_class(fns, autoreset_mode=AutoresetMode.SAME_STEP)
    try:
        _, info = vec.reset(seed=[0, 1])
        tokens = list(info["scene_token"])
        _, rewards, terminated, _, info = vec.step(_plans_for(tokens))
        assert terminated.all() and list(info["final_info"]["scene_token"]) == tokens
        assert np.all((rewards >= 0) & (rewards <= 1))
    finally:
        vec.close()


@pytest.mark.parametrize("version", ["v1", "v2"])
def test_score_many_equals_score_scene_by_scene(version):
    scenes = [generate_scene("synthetic-val", i) for i in range(5)]
    rng = np.random.default_rng(0)
    groups = [
        (s, constant_velocity_plan(s)[None] + rng.normal(0, 0.5, (1 + i % 3, 8, 3))) for i, s in enumerate(scenes)
    ]
    for (scene, plans), many in zip(groups, score_many(groups, version), strict=False):
        one = score(scene, plans, version)
        for name in ("NC", "DAC", "DDC", "EP", "TTC", "C", "TLC", "LK", "HC", "PDMS", "EPDMS"):
            np.testing.assert_array_equal(getattr(many, name), getattr(one, name))
        np.testing.assert_array_equal(many.states, one.states)
