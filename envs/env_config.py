"""`NavsimPlanConfig`: the one way to configure the envs, `gym.make(..., config={...})`."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from navplan.envs.action_space import ACTION_MODES
from navplan.envs.observation import ObservationConfig
from navplan.scoring.traffic.parameters import NON_REACTIVE, REACTIVE, check_traffic_agents


@dataclass(frozen=True)
class NavsimPlanConfig:
    """Environment configuration; unknown keys are rejected by `from_dict`."""

    version: str = "v1"
    """Reward: "v1" -> PDMS; "v2" -> per-frame EPDMS without EC (weights over 14); "v2-two-stage" ->
    NAVSIM's two-stage EPDMS, an episode of two plans (`envs.two_stage_episode`)."""
    scenes: Any = "synthetic-train"
    """A synthetic split name, a `navsim_ref_scene/1` JSON file or folder, a `.npz` scene store, or a SceneSource."""
    scene_limit: int | None = None
    """Use only the first N scenes of the source."""
    scene_order: str = "random"
    """"random": each reset draws a scene with the env's seeded RNG; "cycle": scenes in order."""
    action_mode: str = "poses"
    """"poses": Box((8, 3)) in metres / radians; "flat_normalized": Box(-1, 1, (24,))."""
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    """Sizes of the observation arrays and the optional BEV raster (dict of ObservationConfig fields)."""
    human_filter: bool = True
    """v2: set a metric to 1 where the logged human fails it too (NAVSIM v2.2's filter)."""
    cache_size: int = 4096
    """Scenes whose scoring cache and observation are kept in memory (LRU)."""
    features: str | None = None
    """`package.module:Name` of your own per-scene features, joined by scene token (`envs.scene_features`)."""
    mapping: str | None = None
    """"v2-two-stage": navsim's two-stage split file (`*_two_stage.yaml`, or JSON) where the scenes carry none."""
    traffic_agents: str | None = None
    """"non_reactive": agents replay their logs; "reactive" (v2): vehicles follow their lanes with IDM and
    react to the plan (NAVSIM v2.2's policy). None: NAVSIM's default, reactive for "v2-two-stage" only."""

    @property
    def traffic_policy(self) -> str:
        """The traffic agents plans are scored among (`traffic_agents`, or NAVSIM's default)."""
        if self.traffic_agents is not None:
            return self.traffic_agents
        return REACTIVE if self.version == "v2-two-stage" else NON_REACTIVE

    @property
    def scorer_version(self) -> str:
        """The version each plan is scored with ("v2" for two-stage episodes)."""
        return "v2" if self.version == "v2-two-stage" else self.version

    def __post_init__(self):
        if self.version not in ("v1", "v2", "v2-two-stage"):
            raise ValueError(f"config version must be 'v1', 'v2' or 'v2-two-stage', got {self.version!r}")
        if self.mapping is not None and (not isinstance(self.mapping, str) or self.version != "v2-two-stage"):
            raise ValueError(
                f"config mapping is a two-stage split file for version 'v2-two-stage', got {self.mapping!r}"
            )
        if self.traffic_agents is not None:
            try:
                check_traffic_agents(self.traffic_agents, self.scorer_version)
            except ValueError as error:
                raise ValueError(f"config {error}") from None
        if self.scene_order not in ("random", "cycle"):
            raise ValueError(f"config scene_order must be 'random' or 'cycle', got {self.scene_order!r}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"config action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if self.scene_limit is not None and (
            isinstance(self.scene_limit, bool) or not isinstance(self.scene_limit, int) or self.scene_limit < 1
        ):
            raise ValueError(f"config scene_limit must be a positive integer or None, got {self.scene_limit!r}")
        if isinstance(self.cache_size, bool) or not isinstance(self.cache_size, int) or self.cache_size < 1:
            raise ValueError(f"config cache_size must be a positive integer, got {self.cache_size!r}")
        if not isinstance(self.human_filter, bool):
            raise ValueError(f"config human_filter must be True or False, got {self.human_filter!r}")
        if not isinstance(self.observation, ObservationConfig):
            fields = sorted(f.name for f in dataclasses.fields(ObservationConfig))
            raise ValueError(f"config observation must be a dict of {fields}, got {self.observation!r}")
        if self.features is not None and not isinstance(self.features, str):
            raise ValueError(f"config features must be a 'package.module:Name' string, got {self.features!r}")
        if isinstance(self.scenes, str) and not self.scenes.strip():
            raise ValueError(
                "config scenes is empty: give a split name (e.g. synthetic-train), highway-N, a path or "
                "package.module:Name"
            )

    @classmethod
    def from_dict(cls, config: Mapping[str, Any] | NavsimPlanConfig | None, **defaults: Any) -> NavsimPlanConfig:
        """Build from a mapping; `defaults` are the env's own defaults (overridden by `config`)."""
        if isinstance(config, cls):
            return config
        if config is None:
            config = {}
        if not isinstance(config, Mapping):
            raise TypeError(f"config must be a dict or NavsimPlanConfig, got {type(config).__name__}")
        merged = {**defaults, **config}
        _reject_unknown(merged, cls, "config")
        observation = merged.get("observation", ObservationConfig())
        if not isinstance(observation, (Mapping, ObservationConfig)):
            fields = sorted(f.name for f in dataclasses.fields(ObservationConfig))
            raise ValueError(f"config observation must be a dict of {fields}, got {observation!r}")
        if isinstance(observation, Mapping):
            _reject_unknown(observation, ObservationConfig, "config observation")
            observation = ObservationConfig(**observation)
        merged["observation"] = observation
        return cls(**merged)


def _reject_unknown(mapping: Mapping, kind: type, where: str) -> None:
    known = {f.name for f in dataclasses.fields(kind)}
    unknown = sorted(set(mapping) - known)
    if unknown:
        raise ValueError(f"unknown {where} key(s) {unknown}; known keys: {sorted(known)}")


def check_render_mode(render_mode) -> None:
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
