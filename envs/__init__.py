"""navplan's gymnasium environments: observations, the BEV raster, rendering and the env config.

Importing `navplan.envs` registers `NavsimPlan-v0` and `HighwayPlan-v0` (also reachable as
`gym.make("navplan.envs:NavsimPlan-v0")`, which subprocess vector envs need).
"""

from gymnasium.envs.registration import register, registry

for _name, _entry, _vector in (
    ("NavsimPlan-v0", "navplan.envs.navsim_plan:NavsimPlanEnv", "navplan.envs.navsim_vector:NavsimPlanVectorEnv"),
    ("HighwayPlan-v0", "navplan.envs.highway_plan:HighwayPlanEnv", "navplan.envs.highway_plan:HighwayPlanVectorEnv"),
):
    if _name not in registry:
        register(id=_name, entry_point=_entry, vector_entry_point=_vector, disable_env_checker=False)
