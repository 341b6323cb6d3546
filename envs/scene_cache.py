"""An LRU of per-scene work (scoring cache + observation), shared by the single and vector envs.

Building a scene's scoring cache (route, drivable map, PDM-Closed reference) costs ~25 ms; the
cache makes every later episode on that scene cost only the scorer call.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from navplan.data.scene_source import SceneSource
from navplan.envs.env_config import NavsimPlanConfig
from navplan.envs.observation import ObservationConfig, build_observation, observation_space
from navplan.envs.scene_features import SceneFeatures, load_scene_features
from navplan.scoring.cache import ScoringCache
from navplan.sources.catalog import open_source


@dataclass(frozen=True)
class SceneEntry:
    index: int
    cache: ScoringCache
    observation: dict[str, np.ndarray]

    @property
    def token(self) -> str:
        return self.cache.scene.token


class SceneCache:
    def __init__(
        self,
        source: SceneSource,
        observation: ObservationConfig,
        size: int,
        version: str | None = None,
        features: SceneFeatures | None = None,
    ):
        """`version`: the env's scorer version; a scene that cannot score it (a metric cache of the
        other NAVSIM version) is refused by name when it is drawn. `features`: a user's own features
        joined to each observation by scene token."""
        self.source = source
        self.observation_config = observation
        self.size = size
        self.version = version
        self.features = features
        self.observation_space = observation_space(observation)
        if features is not None:
            self.observation_space = spaces.Dict({**self.observation_space.spaces, **features.space.spaces})
        self._entries: OrderedDict[int, SceneEntry] = OrderedDict()
        self._token_index: dict[str, int] | None = None

    @classmethod
    def from_config(cls, config) -> SceneCache:
        """The cache of an env config (`NavsimPlanConfig`): its scene source, observation, size."""
        source = open_source(config.scenes, config.scene_limit)
        reserved = set(observation_space(config.observation).spaces)
        features = None if config.features is None else load_scene_features(config.features, reserved)
        return cls(source, config.observation, config.cache_size, config.scorer_version, features)

    def __len__(self) -> int:
        return len(self.source)

    @property
    def token_index(self) -> dict[str, int]:
        """token -> index of every scene of the source (built once: finding a frame's predecessor)."""
        if self._token_index is None:
            self._token_index = {self.source.token(i): i for i in range(len(self.source))}
        return self._token_index

    def get(self, index: int) -> SceneEntry:
        entry = self._entries.get(index)
        if entry is not None:
            self._entries.move_to_end(index)
            return entry
        stored = self.source.stored_cache(index) if hasattr(self.source, "stored_cache") else {}
        cache = ScoringCache(
            self.source.scene(index), {name.removeprefix("pdm_closed_"): poses for name, poses in stored.items()}
        )
        if self.version is not None:
            cache.check_version(self.version)
        observation = build_observation(cache, self.observation_config)
        if self.features is not None:
            observation.update(self.features(cache.scene.token))
        observation = {key: _frozen(value) for key, value in observation.items()}
        entry = SceneEntry(index, cache, observation)
        self._entries[index] = entry
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)
        return entry


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def scene_cache(scenes, observation: dict, limit: int | None = None) -> SceneCache:
    """Every scene of a source (split name, folder, store) kept in memory, with the observation of
    `observation` (an env config's dict): training and studies revisit them all."""
    config = NavsimPlanConfig.from_dict(
        {"scenes": scenes, "scene_limit": limit, "observation": observation, "cache_size": 10**6}
    )
    return SceneCache(open_source(config.scenes, config.scene_limit), config.observation, config.cache_size)
