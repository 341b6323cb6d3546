"""`NavsimPlan-v0`: one recorded scene per episode, one plan per episode, PDMS as the reward.

    env = gym.make("NavsimPlan-v0", config={"version": "v2"})
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(plan)   # terminated is always True

`info` after `step` holds the version's sub-scores (v1: NC DAC DDC EP TTC C PDMS; v2: NC DAC
DDC TLC EP TTC LK HC EPDMS), the raw progress, the scene token and the log name. `env.unwrapped.score(plans)`
scores a batch of plans
on the current scene without changing any state.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from navplan.envs.action_space import action_to_plans, plan_action_space
from navplan.envs.env_config import NavsimPlanConfig, check_render_mode
from navplan.envs.rendering import DrawnPlan, drawn_plan, render_scene
from navplan.envs.scene_cache import SceneCache, SceneEntry
from navplan.envs.two_stage_episode import TWO_STAGE, TwoStageGroups, two_stage_mapping_of
from navplan.scoring.scorer import V1_NAMES, V2_NAMES, Scores, check_plans, score

INFO_SCORES = {"v1": V1_NAMES, "v2": tuple(name for name in V2_NAMES if name != "EC")}


def step_info(scores: Scores, i: int, entry: SceneEntry) -> dict[str, Any]:
    """The info of one scored plan: the version's sub-scores (EC needs two frames, so v2 leaves it
    out), raw progress (m), scene token, log name; fixed keys, Python floats and strings only."""
    info: dict[str, Any] = {name: float(getattr(scores, name)[i]) for name in INFO_SCORES[scores.version]}
    info["raw_progress"] = float(scores.raw_progress[i])
    info.update(scene_info(entry))
    return info


def scene_info(entry: SceneEntry) -> dict[str, Any]:
    return {"scene_token": entry.token, "log_name": entry.cache.scene.log_name}


def check_reset_options(options) -> None:
    """`reset(options=...)` takes a dict (or None); a string or list there is a mistake, named."""
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict (or None), got {type(options).__name__} {options!r}")


class NavsimPlanEnv(gym.Env):
    """`NavsimPlan-v0`: plan one recorded scene, scored as NAVSIM scores it.

    ## Description
    One episode is one scene of the configured source (a synthetic split, a NAVSIM / OpenScene or
    Argoverse 2 folder, JSON scenes, a store, or a `SceneSource` of your own). The planner sees the
    ego-frame observation of the current frame and answers with one 4 s plan; the plan is tracked by
    NAVSIM's LQR controller on a kinematic bicycle at 10 Hz while the other agents replay their logs.

    ## Action space
    `Box((8, 3))`: poses (x m, y m, heading rad) in the ego frame at 0.5 s, x in [-50, 150], y in
    [-100, 100], heading in [-pi, pi]; with `action_mode="flat_normalized"`, `Box(-1, 1, (24,))`
    mapped linearly onto those bounds. A malformed plan raises `ValueError` naming what is wrong.

    ## Observation space
    A `Dict` (`envs.observation`): `ego_status` [8], `ego_history` [4, 5], `agents` [32, 15] with
    `agents_mask`, their 2 s history `agents_history` [32, 4, 4] with `agents_history_mask`,
    `map_polylines` [48, 20, 2] with `map_attributes` and `map_mask`, `route` [20, 3], and `bev`
    [11, 64, 64] (seven layers now, four of the agents at -0.5 ... -2 s) when
    `observation={"bev": True}`; sizes are configurable.

    ## Reward
    PDMS (`version="v1"`) or per-frame EPDMS without EC (`"v2"`), in [0, 1]; `info` holds the
    version's sub-scores, `raw_progress`, `scene_token` and `log_name`.

    ## Episode end
    `terminated` is True after the one step; `truncated` is always False.

    ## Arguments
    `gym.make("NavsimPlan-v0", config={...}, render_mode="rgb_array")`: `config` keys are the fields
    of `envs.env_config.NavsimPlanConfig` (`version`, `scenes`, `scene_limit`, `scene_order`,
    `action_mode`, `observation`, `human_filter`, `cache_size`); an unknown key raises.
    `reset(options={"scene_token": ...})` picks a scene; `score(plans)` scores plans on the current
    scene without changing state.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, config: dict | None = None, render_mode: str | None = None, _defaults: dict | None = None):
        self.config = NavsimPlanConfig.from_dict(config, **(_defaults or {}))
        check_render_mode(render_mode)
        self.render_mode = render_mode
        self.scenes = SceneCache.from_config(self.config)
        self.groups: TwoStageGroups | None = None
        if self.config.version == TWO_STAGE:
            self.groups = TwoStageGroups(self.scenes, two_stage_mapping_of(self.scenes.source, self.config.mapping))
        self.action_space = plan_action_space(self.config.action_mode)
        self.observation_space = self.scenes.observation_space
        self._entry: SceneEntry | None = None
        self._cursor = 0
        self._done = False
        self._last_drawn: DrawnPlan | None = None
        self._stage_one: tuple[float, dict] | None = None  # two-stage: the first stage's EPDMS and info

    # --- episode ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_reset_options(options)
        super().reset(seed=seed)
        if seed is not None:  # a seed also fixes where the cycle starts: same seed, same scenes
            self._cursor = int(self.np_random.integers(len(self.scenes)))
        index = self._choose_scene(options or {})
        self._entry = self.scenes.get(index)
        self._done = False
        self._last_drawn = None
        self._stage_one = None
        return self._observation(), scene_info(self._entry)

    def step(self, action):
        if self._entry is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over (one plan per scene): call reset() for the next scene")
        plan = action_to_plans(action, self.config.action_mode)
        scores = self._score(plan[None])
        self._last_drawn = drawn_plan("plan", plan, scores)
        info = step_info(scores, 0, self._entry)
        if self.groups is not None:
            return self._two_stage_step(plan, float(scores.reward[0]), info)
        self._done = True
        return self._observation(), float(scores.reward[0]), True, False, info

    def _two_stage_step(self, plan: np.ndarray, value: float, info: dict):
        """Stage one: draw the follow-up the plan leads to (or end, its EPDMS 0); stage two: S1 x S2.
        Both steps' `info` hold the same keys: the stage, the frame's sub-scores, S1, the follow-up and
        its weight, and S1 x S2 (NaN until the episode ends)."""
        if self._stage_one is None:
            staged = {"stage": 1, "stage_one_EPDMS": value, "follow_up_token": "", "follow_up_weight": 0.0}
            if value == 0.0:
                self._done = True
                return self._observation(), 0.0, True, False, {**info, **staged, "two_stage_EPDMS": 0.0}
            index, weight = self.groups.draw(self._entry, plan, self.np_random)
            self._entry = self.scenes.get(index)
            self._last_drawn = None
            staged.update(follow_up_token=self._entry.token, follow_up_weight=weight)
            self._stage_one = (value, staged)
            return self._observation(), 0.0, False, False, {**info, **staged, "two_stage_EPDMS": float("nan")}
        first, staged = self._stage_one
        self._done = True
        result = {**info, **staged, "stage": 2, "two_stage_EPDMS": first * value}
        return self._observation(), first * value, True, False, result

    def score(self, plans) -> Scores:
        """Score plans [K, 8, 3] (ego frame) on the current scene; no state changes."""
        if self._entry is None:
            raise RuntimeError("call reset() before score()")
        return self._score(check_plans(plans))

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        if self._entry is None:
            raise RuntimeError("call reset() before render()")
        return render_scene(
            self._entry.cache,
            () if self._last_drawn is None else (self._last_drawn,),
            score_name="PDMS" if self.config.version == "v1" else "EPDMS",
        )

    # --- accessors for policies that need the true scene (log replay, PDM-Closed, oracles) ---------
    @property
    def scene(self):
        return None if self._entry is None else self._entry.cache.scene

    @property
    def scoring_cache(self):
        return None if self._entry is None else self._entry.cache

    # --- internals ----------------------------------------------------------------------------
    def _score(self, plans: np.ndarray) -> Scores:
        return score(
            self._entry.cache,
            plans,
            self.config.scorer_version,
            human_filter=self.config.human_filter,
            traffic_agents=self.config.traffic_policy,
        )

    def _observation(self) -> dict[str, np.ndarray]:
        return {key: value.copy() for key, value in self._entry.observation.items()}

    def _choose_scene(self, options: dict) -> int:
        unknown = sorted(set(options) - {"scene_token", "scene_index"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: ['scene_index', 'scene_token']")
        source = self.scenes.source
        if "scene_token" in options:
            if not isinstance(options["scene_token"], str):
                raise ValueError(
                    f"reset option scene_token must be a scene token (a string), got {options['scene_token']!r}"
                )
            index = source.index_of(options["scene_token"])
            if self.groups is not None and not self.groups.is_first(index):
                raise ValueError(f"scene_token {options['scene_token']!r} is not the first stage of a two-stage group")
            return index
        if "scene_index" in options:
            index = options["scene_index"]
            if not isinstance(index, (int, np.integer)) or isinstance(index, bool) or not 0 <= index < len(source):
                raise ValueError(f"scene_index must be an integer in [0, {len(source)}), got {index!r}")
            if self.groups is not None and not self.groups.is_first(int(index)):
                raise ValueError(f"scene_index {index} is not the first stage of a two-stage group")
            return int(index)
        choices = len(source) if self.groups is None else len(self.groups.first)
        if self.config.scene_order == "cycle":
            index = self._cursor % choices
            self._cursor += 1
        else:
            index = int(self.np_random.integers(choices))
        return index if self.groups is None else self.groups.first[index]
