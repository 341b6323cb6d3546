"""`HighwayPlan-v0`: `NavsimPlan-v0` on scenes made with highway-env (`sources.highway`).

The scenes (1,000 by default, `config={"scenes": "highway-N"}` for another count) are generated
once and cached; episodes cycle through them, so an episode costs one scorer call, not a
highway-env simulation.
"""

from __future__ import annotations

from navplan.envs.navsim_plan import NavsimPlanEnv
from navplan.envs.navsim_vector import NavsimPlanVectorEnv

HIGHWAY_DEFAULTS = {"scenes": "highway-1000", "scene_order": "cycle"}


class HighwayPlanEnv(NavsimPlanEnv):
    """`HighwayPlan-v0`: `NavsimPlanEnv` (same spaces, reward, episode end and `config`) on
    highway-env scenes, `config={"scenes": "highway-N"}` (1,000 by default), cycled in order."""

    def __init__(self, config: dict | None = None, render_mode: str | None = None):
        super().__init__(config, render_mode, _defaults=HIGHWAY_DEFAULTS)


class HighwayPlanVectorEnv(NavsimPlanVectorEnv):
    """The native vector form of `HighwayPlan-v0` (`NavsimPlanVectorEnv` on highway-env scenes)."""

    def __init__(
        self,
        num_envs: int = 1,
        config: dict | None = None,
        group_size: int = 1,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
    ):
        super().__init__(
            num_envs, config, group_size, render_mode, _defaults=HIGHWAY_DEFAULTS, max_episode_steps=max_episode_steps
        )
