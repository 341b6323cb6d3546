"""`HighwayPlan-v0`: `NavsimPlan-v0` on scenes made with highway-env (`envs.data.highway`).

The scenes (1,000 by default, `config={"scenes": "highway-N"}` for another count) are generated
once and cached; episodes cycle through them, so an episode costs one scorer call, not a
highway-env simulation.
"""

from __future__ import annotations

from typing import Optional

from navplan.envs.navsim_plan import NavsimPlanEnv
from navplan.envs.navsim_vector import NavsimPlanVectorEnv

HIGHWAY_DEFAULTS = {"scenes": "highway-1000", "scene_order": "cycle"}


class HighwayPlanEnv(NavsimPlanEnv):
    def __init__(self, config: Optional[dict] = None, render_mode: Optional[str] = None):
        super().__init__(config, render_mode, _defaults=HIGHWAY_DEFAULTS)


class HighwayPlanVectorEnv(NavsimPlanVectorEnv):
    def __init__(self, num_envs: int = 1, config: Optional[dict] = None, group_size: int = 1, render_mode: Optional[str] = None, **kwargs):
        super().__init__(num_envs, config, group_size, render_mode, _defaults=HIGHWAY_DEFAULTS, **kwargs)
