"""`navplan render`: a bird's-eye PNG of one scene with a baseline's plan and its rollout."""

from __future__ import annotations

import sys

import numpy as np

from navplan.envs.data.sources import UnknownSceneError, open_source
from navplan.envs.planning.baselines import constant_velocity_plan, human_plan, pdm_closed_plan
from navplan.envs.rendering import render_scene, write_png
from navplan.envs.scoring.cache import ScoringCache
from navplan.envs.scoring.scorer import score

PLANNERS = ("constant_velocity", "human", "pdm_closed", "none")


def baseline_plan(name: str, cache: ScoringCache, version: str) -> np.ndarray | None:
    if name == "constant_velocity":
        return constant_velocity_plan(cache.scene)
    if name == "human":
        if cache.scene.human_future is None:
            raise ValueError(f"scene {cache.scene.token!r} has no human future to replay")
        return human_plan(cache.scene)[:8]
    if name == "pdm_closed":
        return pdm_closed_plan(cache, version)
    return None


def run_render(scenes: str, token: str | None, planner: str, out: str, version: str = "v1") -> int:
    source = open_source(scenes)
    try:
        index = 0 if token is None else source.index_of(token)
    except UnknownSceneError as error:
        print(f"navplan render: {error}", file=sys.stderr)
        return 2
    cache = ScoringCache(source.scene(index))
    plan = baseline_plan(planner, cache, version)
    rollout = None
    if plan is not None:
        scores = score(cache, plan[None], version)
        rollout = scores.states[0]
        print(f"{cache.scene.token}: {planner} {'PDMS' if version == 'v1' else 'EPDMS'} = {scores.reward[0]:.4f}")
    write_png(render_scene(cache, plan, rollout), out)
    print(f"wrote {out}")
    return 0
