"""NavsimPlan-v0 and HighwayPlan-v0: the gymnasium contract, rewards, bad input, rendering."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import navplan.envs  # noqa: F401  (registers the envs)
from navplan.data.geometry import absolute_to_relative
from navplan.data.scene_source import UnknownSceneError
from navplan.envs.action_space import PLAN_HIGH, PLAN_LOW, plans_to_action
from navplan.scoring.planning.baselines import constant_velocity_plan, human_plan
from navplan.scoring.scorer import score

HIGHWAY = {"scenes": "highway-24"}
CONFIGS = [
    ("NavsimPlan-v0", {}),
    ("NavsimPlan-v0", {"version": "v2", "action_mode": "flat_normalized", "observation": {"bev": True}}),
    ("HighwayPlan-v0", HIGHWAY),
    ("HighwayPlan-v0", {**HIGHWAY, "version": "v2", "action_mode": "flat_normalized"}),
]


@pytest.mark.parametrize("name,config", CONFIGS)
def test_check_env_passes_without_warnings(name, config):
    env = gym.make(name, config=config, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_reachable_by_module_path():
    env = gym.make("navplan.envs:NavsimPlan-v0", config={"scene_limit": 4})
    obs, info = env.reset(seed=0)
    assert info["scene_token"].startswith("synthetic-train-")


def test_reward_is_pdms_of_the_scorer_and_info_holds_every_subscore():
    env = gym.make("NavsimPlan-v0")
    env.reset(seed=3)
    scene = env.unwrapped.scene
    plan = human_plan(scene)[:8]
    _, reward, terminated, truncated, info = env.step(plan.astype(np.float32))
    expected = score(scene, plan.astype(np.float32).astype(np.float64)[None])
    assert terminated and not truncated
    assert reward == pytest.approx(expected.PDMS[0], abs=0)
    assert {"NC", "DAC", "DDC", "EP", "TTC", "C", "PDMS", "raw_progress", "scene_token", "log_name"} <= set(info)
    assert info["scene_token"] == scene.token and info["log_name"] == scene.log_name
    assert all(type(info[k]) is float for k in ("NC", "DAC", "DDC", "EP", "TTC", "C", "PDMS"))


def test_v2_reward_is_epdms_without_extended_comfort():
    env = gym.make("NavsimPlan-v0", config={"version": "v2"})
    env.reset(seed=11)
    scene = env.unwrapped.scene
    plan = constant_velocity_plan(scene).astype(np.float32)
    _, reward, *_, info = env.step(plan)
    ref = score(scene, plan.astype(np.float64)[None], "v2")
    assert np.isnan(ref.EC[0])  # no previous plan: weights over 14
    assert reward == ref.EPDMS[0]
    assert "EC" not in info and {"TLC", "LK", "HC", "EPDMS"} <= set(info)


def test_same_seed_and_plan_give_identical_rewards_and_seeds_differ():
    def run(seed):
        env = gym.make("NavsimPlan-v0", config={"version": "v2"})
        _, info = env.reset(seed=seed)
        plan = constant_velocity_plan(env.unwrapped.scene).astype(np.float32)
        return info["scene_token"], env.step(plan)[1]

    assert run(5) == run(5)
    tokens = {run(seed)[0] for seed in range(6)}
    assert len(tokens) > 1


def test_reset_by_scene_token_and_cycle_order():
    env = gym.make("NavsimPlan-v0", config={"scene_order": "cycle", "scene_limit": 3})
    assert [env.reset()[1]["scene_token"] for _ in range(4)] == [
        "synthetic-train-00000",
        "synthetic-train-00001",
        "synthetic-train-00002",
        "synthetic-train-00000",
    ]
    _, info = env.reset(options={"scene_token": "synthetic-train-00002"})
    assert info["scene_token"] == "synthetic-train-00002"


def test_flat_normalized_maps_onto_the_pose_bounds():
    env = gym.make("NavsimPlan-v0", config={"action_mode": "flat_normalized"})
    poses = gym.make("NavsimPlan-v0")
    env.reset(seed=2)
    poses.reset(seed=2)
    plan = constant_velocity_plan(env.unwrapped.scene)
    flat = plans_to_action(plan, "flat_normalized")
    assert flat.shape == (24,) and np.all(np.abs(flat) <= 1)
    r_flat = env.step(flat)[1]
    r_pose = poses.step(plans_to_action(plan, "poses"))[1]
    assert r_flat == pytest.approx(r_pose, abs=1e-3)  # the float32 action moves poses by < 1e-5 m: EP by far less
    assert np.allclose(plans_to_action(np.broadcast_to(PLAN_LOW, (8, 3)), "flat_normalized"), -1)
    assert np.allclose(plans_to_action(np.broadcast_to(PLAN_HIGH, (8, 3)), "flat_normalized"), 1)


@pytest.mark.parametrize(
    "bad,message",
    [
        (np.zeros((7, 3)), "shape"),
        (np.zeros(24), "shape"),
        (np.full((8, 3), np.nan), "NaN"),
        (np.full((8, 3), np.inf), "non-finite"),
        ("straight", "numbers"),
        (np.full((8, 3), 400.0), "outside"),
    ],
)
def test_bad_actions_raise_and_the_env_stays_usable(bad, message):
    env = gym.make("NavsimPlan-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(bad)
    plan = constant_velocity_plan(env.scene).astype(np.float32)
    assert np.isfinite(env.step(plan)[1])


def test_bad_config_scene_token_and_options_name_the_problem():
    with pytest.raises(ValueError, match="unknown config key.*'versoin'"):
        gym.make("NavsimPlan-v0", config={"versoin": "v2"})
    with pytest.raises(ValueError, match="unknown config observation key.*'agents'"):
        gym.make("NavsimPlan-v0", config={"observation": {"agents": 3}})
    with pytest.raises(ValueError, match="version"):
        gym.make("NavsimPlan-v0", config={"version": "v3"})
    env = gym.make("NavsimPlan-v0").unwrapped
    with pytest.raises(UnknownSceneError, match="nope"):
        env.reset(options={"scene_token": "nope"})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"token": "x"})
    env.reset(seed=0)
    assert np.isfinite(env.step(constant_velocity_plan(env.scene).astype(np.float32))[1])


def test_step_after_the_episode_ends_asks_for_reset():
    env = gym.make("NavsimPlan-v0").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((8, 3), np.float32))
    env.reset(seed=0)
    env.step(constant_velocity_plan(env.scene).astype(np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(constant_velocity_plan(env.scene).astype(np.float32))


def test_batched_score_changes_no_state_and_matches_step():
    env = gym.make("NavsimPlan-v0").unwrapped
    env.reset(seed=4)
    plans = np.stack([constant_velocity_plan(env.scene), human_plan(env.scene)[:8]]).astype(np.float32)
    batch = env.score(plans)
    token = env.scene.token
    assert env.scene.token == token
    assert env.step(plans[1])[1] == batch.PDMS[1]


def test_different_plans_change_the_rendered_plan():
    env = gym.make("NavsimPlan-v0", render_mode="rgb_array")
    env.reset(seed=1)
    scene = env.unwrapped.scene
    env.step(constant_velocity_plan(scene).astype(np.float32))
    first = env.render()
    env.reset(seed=1)
    stop = np.zeros((8, 3), np.float32)
    env.step(stop)
    second = env.render()
    assert first.shape == (400, 400, 3) and first.dtype == np.uint8
    assert (first != second).any(axis=-1).sum() > 50


def test_observation_is_in_the_ego_frame_and_hides_occluded_agents():
    env = gym.make("NavsimPlan-v0").unwrapped
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        scene = env.scene
        # the ego in its own frame: zero to float32 rounding of the transform
        assert np.allclose(obs["ego_history"][-1, :3], 0.0, atol=1e-5)
        assert abs(obs["route"][0, 1]) < 4.0  # the route starts at the ego's lane
        visible = scene.agent_valid[:, 0] & ~(scene.agent_occluded if scene.agent_occluded is not None else False)
        assert obs["agents_mask"].sum() <= visible.sum()
        if scene.agent_occluded is not None and scene.agent_occluded.any():
            hidden = scene.agent_poses[scene.agent_occluded, 0, :2]
            local = absolute_to_relative(scene.ego[:3], np.column_stack([hidden, np.zeros(len(hidden))]))[:, :2]
            shown = obs["agents"][obs["agents_mask"] > 0, :2]
            distance = np.abs(shown[:, None, :] - local[None].astype(np.float32)).sum(-1)
            assert not (distance < 1e-3).any()
            return
    pytest.fail("no scene with occluded agents among the first 40 seeds")


def test_highway_scenes_are_deterministic_and_scored_by_the_same_scorer():
    from navplan.data.highway import generate_highway_scene
    from navplan.sources.store import scenes_equal

    a, b = generate_highway_scene(3), generate_highway_scene(3)
    assert scenes_equal([a], [b])
    assert a.source == "highway" and a.human_future.shape == (10, 3) and a.num_agents > 0
    human = score(a, a.human_future[None, :8])
    assert human.NC[0] == 1.0 and human.DAC[0] == 1.0
    env = gym.make("HighwayPlan-v0", config=HIGHWAY)
    tokens = [env.reset()[1]["scene_token"] for _ in range(25)]
    assert tokens[0] == tokens[24] and len(set(tokens)) == 24  # cycles through its cached scenes


def test_cached_features_come_by_scene_token(tmp_path):
    from navplan.core.feature_cache import write_features

    tokens = [f"synthetic-train-{i:05d}" for i in range(3)]
    features = np.arange(3 * 4 * 5, dtype=np.float32).reshape(3, 4, 5)
    path = tmp_path / "vlm.npz"
    write_features(path, tokens, features)
    env = gym.make("NavsimPlan-v0", config={"scene_limit": 3, "observation": {"features_path": str(path)}})
    obs, info = env.reset(options={"scene_token": tokens[2]})
    np.testing.assert_array_equal(obs["features"], features[2])
    assert env.observation_space["features"].shape == (4, 5)
    write_features(path.with_name("short.npz"), tokens[:1], features[:1])
    short = gym.make(
        "NavsimPlan-v0", config={"scene_limit": 3, "observation": {"features_path": str(path.with_name("short.npz"))}}
    )
    with pytest.raises(KeyError, match="synthetic-train-00002"):
        short.reset(options={"scene_token": tokens[2]})


def test_a_render_shows_a_legend_each_plans_score_and_a_collision_mark():
    from navplan.envs.rendering import DrawnPlan, drawn_plan, render_scene
    from navplan.scoring.cache import ScoringCache
    from navplan.scoring.scorer import score
    from tests.scenes import straight_plan, straight_road

    # a stopped car ahead in the ego lane
    cache = ScoringCache(straight_road(agents=[("vehicle", 25.0, 0.0, 0.0, 0.0, 0.0)]))
    crash, stop = straight_plan(10.0), straight_plan(0.5)
    scores = score(cache, np.stack([crash, stop]), "v1")
    assert scores.NC[0] == 0 and scores.NC[1] == 1 and np.isfinite(scores.collision_step[0])
    drawn = [drawn_plan("crash", crash, scores, 0), drawn_plan("stop", stop, scores, 1)]
    assert drawn[0].collision_step == scores.collision_step[0] and drawn[1].collision_step is None
    marked = render_scene(cache, drawn)
    unmarked = render_scene(cache, [DrawnPlan(d.label, d.plan, d.rollout, d.score, None) for d in drawn])
    mark = np.all(marked == (255, 40, 40), axis=-1)
    assert mark.sum() > 20 and not np.all(unmarked == (255, 40, 40), axis=-1).any()
    plain = render_scene(cache, drawn, legend=False)
    # the legend's black box
    assert (marked[4:40, 4:120] == 0).all(axis=-1).mean() > 0.3 and not (plain[4:40, 4:120] == 0).all(axis=-1).any()


def test_a_render_shows_the_human_future_over_a_plan_on_it_and_no_plan_in_red_light_red():
    from navplan.data.synthetic import generate_scene
    from navplan.envs.rendering import HUMAN, PLAN_COLOURS, RED_LIGHT, drawn_plan, render_scene
    from navplan.scoring.cache import ScoringCache
    from navplan.scoring.scorer import score

    assert RED_LIGHT not in PLAN_COLOURS
    scene = generate_scene("synthetic-mini", 29)
    cache = ScoringCache(scene)
    plan = scene.human_future[:8]
    image = render_scene(cache, [drawn_plan("human plan", plan, score(cache, plan[None], "v1"))], legend=False)
    human_pixels = np.all(image == np.array(HUMAN, np.uint8), axis=-1).sum()
    assert human_pixels > 8 * 4  # each future pose's ring shows over the plan's dots on the same spot
