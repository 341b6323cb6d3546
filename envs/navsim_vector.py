"""The native vector env of `NavsimPlan-v0`: N episodes stepped with one scorer call per distinct
scene, so G envs on one scene (group-relative RL) cost one batched rollout of G plans.

    envs_ = gym.make_vec("NavsimPlan-v0", num_envs=64, vectorization_mode="vector_entry_point")
    obs, info = envs_.reset(seed=0, options={"scene_tokens": tokens})   # or {"group_size": 8}

Every episode ends after its one step, so every step auto-resets every env in the same step
(gymnasium's SAME_STEP mode, as `SyncVectorEnv(..., autoreset_mode=SAME_STEP)` does): the returned
observation is the next scene's, and the scored step's info and observation are in
`info["final_info"]` and `info["final_obs"]`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from navplan.envs.action_space import action_to_plans, plan_action_space
from navplan.envs.env_config import NavsimPlanConfig, check_render_mode
from navplan.envs.navsim_plan import INFO_SCORES, check_reset_options
from navplan.envs.rendering import DrawnPlan, render_scene
from navplan.envs.scene_cache import SceneCache, SceneEntry
from navplan.scoring.scorer import score_batch


def _check_group_size(size, num_envs: int) -> int:
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1 or num_envs % size:
        raise ValueError(f"group_size must be a positive divisor of num_envs={num_envs}, got {size!r}")
    return int(size)


class NavsimPlanVectorEnv(VectorEnv):
    """`gym.make_vec("NavsimPlan-v0", num_envs, vectorization_mode="vector_entry_point")`: N envs
    whose plans are scored in one batch (one rollout for all plans, one metric pass per distinct
    scene).

    Spaces, reward and `config` are `NavsimPlanEnv`'s, batched. Every step ends each env's episode
    and resets it (`AutoresetMode.SAME_STEP`): the scored step is in `info["final_info"]` and
    `info["final_obs"]`. `group_size=G` makes G consecutive envs share a scene (group-relative RL);
    `reset(options={"scene_tokens": [...]})` picks the scenes.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2, "autoreset_mode": AutoresetMode.SAME_STEP}
    autoreset_mode = AutoresetMode.SAME_STEP  # read by TorchRL's GymWrapper, as on gymnasium's own vector envs

    def __init__(
        self,
        num_envs: int = 1,
        config: dict | None = None,
        group_size: int = 1,
        render_mode: str | None = None,
        _defaults: dict | None = None,
        max_episode_steps: int | None = None,
    ):
        """No other keyword: a typo (`grop_size=4`) fails by its name instead of running with G = 1.
        `max_episode_steps` is what `gym.make_vec` passes for a spec that sets it; an episode is one
        step, so only None or a positive integer is taken, and it changes nothing."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be None or a positive integer, got {max_episode_steps!r}")
        _check_group_size(group_size, int(num_envs))
        check_render_mode(render_mode)
        self.config = NavsimPlanConfig.from_dict(config, **(_defaults or {}))
        if self.config.version == "v2-two-stage":
            raise ValueError(
                "config version 'v2-two-stage': its episodes take two plans, the native vector env one; vectorise "
                'NavsimPlan-v0 with gym.make_vec(..., vectorization_mode="sync") instead'
            )
        self.num_envs = int(num_envs)
        self.group_size = int(group_size)
        self.render_mode = render_mode
        self.scenes = SceneCache.from_config(self.config)
        self.single_action_space = plan_action_space(self.config.action_mode)
        self.single_observation_space = self.scenes.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._entries: list[SceneEntry] | None = None
        self._cursor = 0
        self._last_drawn: list | None = None  # [(entry, DrawnPlan)] of the last scored step, for render()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_reset_options(options)
        super().reset(seed=seed)
        if seed is not None:
            self.single_action_space.seed(seed)
            self._cursor = int(self.np_random.integers(len(self.scenes)))
        self._entries = [self.scenes.get(i) for i in self._choose_scenes(options or {})]
        self._last_drawn = None
        return self._observations(self._entries), self._scene_infos(self._entries)

    def step(self, actions):
        if self._entries is None:
            raise RuntimeError("call reset() before step()")
        plans = action_to_plans(actions, self.config.action_mode, batch=True)
        if len(plans) != self.num_envs:
            raise ValueError(f"actions must hold one plan per env: expected {self.num_envs}, got {len(plans)}")
        rewards, final_info, rollouts, collisions = self._score_batch(self._entries, plans)
        final_obs = np.empty(self.num_envs, dtype=object)
        for i, entry in enumerate(self._entries):
            final_obs[i] = entry.observation
        if self.render_mode is not None:
            self._last_drawn = [
                (entry, DrawnPlan("plan", plan, rollout, float(reward), None if not np.isfinite(step) else float(step)))
                for entry, plan, rollout, reward, step in zip(
                    self._entries, plans, rollouts, rewards, collisions, strict=False
                )
            ]
        self._entries = [self.scenes.get(i) for i in self._draw(self.num_envs)]
        infos = self._scene_infos(self._entries)
        mask = np.ones(self.num_envs, bool)
        infos.update(final_obs=final_obs, _final_obs=mask, final_info=final_info, _final_info=mask.copy())
        done = np.ones(self.num_envs, bool)
        return self._observations(self._entries), rewards, done, np.zeros(self.num_envs, bool), infos

    def score(self, plans) -> np.ndarray:
        """Rewards [num_envs] of plans [num_envs, 8, 3] (one per env, ego frame) on the current scenes;
        no state change."""
        return self.evaluate(plans)[0]

    def evaluate(self, plans) -> tuple[np.ndarray, dict[str, Any], np.ndarray]:
        """(rewards [N], sub-scores and scene identities as arrays, rollouts [N, 41, 11]) of plans on the
        current scenes, with no auto-reset: what trainers that manage episodes themselves need."""
        if self._entries is None:
            raise RuntimeError("call reset() before evaluate()")
        plans = action_to_plans(plans, self.config.action_mode, batch=True)
        if len(plans) != self.num_envs:
            raise ValueError(f"plans must hold one plan per env: expected {self.num_envs}, got {len(plans)}")
        return self._score_batch(self._entries, plans)[:3]

    @property
    def current_indices(self) -> list[int]:
        """Source indices of the scenes the envs are on (equal within a group)."""
        return [] if self._entries is None else [entry.index for entry in self._entries]

    @property
    def current_scenes(self) -> list:
        """The scenes the envs are on (for policies with `requires_scene`)."""
        return [] if self._entries is None else [entry.cache.scene for entry in self._entries]

    def render(self) -> tuple | None:
        if self.render_mode is None or self._entries is None:
            return None
        score_name = "PDMS" if self.config.version == "v1" else "EPDMS"
        if self._last_drawn is None:  # nothing scored yet: the scenes the envs are on
            return tuple(render_scene(e.cache, score_name=score_name) for e in self._entries)
        # the scored scenes
        return tuple(render_scene(e.cache, (drawn,), score_name=score_name) for e, drawn in self._last_drawn)

    # --- internals ----------------------------------------------------------------------------
    def _score_batch(self, entries: list[SceneEntry], plans: np.ndarray):
        """One scorer call per distinct scene; rewards [N], batched infos, rollouts [N, 41, 11], the
        step of each plan's first at-fault collision [N] (inf: none, or filtered)."""
        n = len(entries)
        rewards = np.zeros(n)
        names = INFO_SCORES[self.config.version]
        columns = {name: np.zeros(n) for name in names + ("raw_progress",)}
        rollouts = np.zeros((n, 41, 11))
        collisions = np.full(n, np.inf)
        groups: dict[int, list[int]] = {}
        for i, entry in enumerate(entries):
            groups.setdefault(entry.index, []).append(i)
        batches = [(entries[members[0]].cache, plans[members]) for members in groups.values()]
        scores, _ = score_batch(batches, self.config.version, self.config.human_filter, self.config.traffic_policy)
        rows = np.concatenate([np.asarray(members) for members in groups.values()])  # the batch's order
        rewards[rows] = scores.reward
        rollouts[rows] = scores.states
        collisions[rows] = np.where(scores.NC < 1, scores.collision_step, np.inf)
        for name in names:
            columns[name][rows] = getattr(scores, name)
        columns["raw_progress"][rows] = scores.raw_progress
        info: dict[str, Any] = dict(columns)
        info.update(self._scene_infos(entries))
        for name in list(columns):
            info[f"_{name}"] = np.ones(n, bool)
        return rewards, info, rollouts, collisions

    def _observations(self, entries: list[SceneEntry]) -> dict[str, np.ndarray]:
        keys = entries[0].observation.keys()
        return {key: np.stack([entry.observation[key] for entry in entries]) for key in keys}

    def _scene_infos(self, entries: list[SceneEntry]) -> dict[str, Any]:
        tokens = np.array([e.token for e in entries], dtype=object)
        logs = np.array([e.cache.scene.log_name for e in entries], dtype=object)
        mask = np.ones(len(entries), bool)
        return {"scene_token": tokens, "_scene_token": mask, "log_name": logs, "_log_name": mask.copy()}

    def _choose_scenes(self, options: dict) -> list[int]:
        unknown = sorted(set(options) - {"scene_tokens", "group_size"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: ['group_size', 'scene_tokens']")
        group_size = _check_group_size(options.get("group_size", self.group_size), self.num_envs)
        if "scene_tokens" in options:
            given = options["scene_tokens"]
            if isinstance(given, (str, bytes)) or not isinstance(given, (list, tuple, np.ndarray)):
                raise ValueError(f"reset option scene_tokens must be a list of tokens, got {given!r}")
            tokens = list(given)
            if not all(isinstance(token, str) for token in tokens):
                raise ValueError(f"reset option scene_tokens must hold scene tokens (strings), got {tokens!r}")
            if len(tokens) != self.num_envs:
                raise ValueError(
                    f"scene_tokens must list one token per env: expected {self.num_envs}, got {len(tokens)}"
                )
            indices = [self.scenes.source.index_of(token) for token in tokens]
            self.group_size = group_size
            return indices
        self.group_size = group_size  # only once every option is known to be good
        return self._draw(self.num_envs)

    def _draw(self, count: int) -> list[int]:
        """Scenes for `count` envs: count / group_size distinct draws, each repeated group_size times."""
        groups = count // self.group_size
        size = len(self.scenes)
        if self.config.scene_order == "cycle":
            picks = [(self._cursor + g) % size for g in range(groups)]
            self._cursor += groups
        else:
            picks = self.np_random.integers(size, size=groups).tolist()
        return [int(p) for p in picks for _ in range(self.group_size)]


def make_vector(num_envs: int, config: dict | None = None, group_size: int = 1) -> NavsimPlanVectorEnv:
    """`gym.make_vec("NavsimPlan-v0", num_envs, vectorization_mode="vector_entry_point")` spelled directly."""
    return gym.make_vec(
        "NavsimPlan-v0",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        config=config,
        group_size=group_size,
    )
