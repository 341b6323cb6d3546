"""Rule-based plans every study compares against, as functions of a scene (ego frame, 0.5 s)."""

from __future__ import annotations

import numpy as np

from navplan.data.constants import PLAN_INTERVAL_S, PLAN_POSES
from navplan.data.geometry import absolute_to_relative
from navplan.data.scene import Scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.simulation.state_index import StateIndex as S


def constant_velocity_plan(scene: Scene) -> np.ndarray:
    """NAVSIM's ConstantVelocityAgent: straight ahead at |v| of the current frame, heading 0."""
    speed = float(np.hypot(scene.ego[S.VELOCITY_X], scene.ego[S.VELOCITY_Y]))
    plan = np.zeros((PLAN_POSES, 3))
    plan[:, 0] = (np.arange(PLAN_POSES) + 1) * PLAN_INTERVAL_S * speed
    return plan


def human_plan(scene: Scene) -> np.ndarray:
    """Log replay: the logged future (NAVSIM's HumanAgent)."""
    if scene.human_future is None:
        raise ValueError(f"scene {scene.token!r} has no logged human future")
    return scene.human_future[:PLAN_POSES].copy()


def pdm_closed_plan(cache: ScoringCache, version: str = "v1", forecast: str = "constant_velocity") -> np.ndarray:
    """PDM-Closed's trajectory at 0.5 s in the ego frame (the poses its metric cache stores); another
    `forecast` of the agents (`constant_acceleration`) plans it anew against that."""
    full = (
        cache.pdm_closed(version).poses
        if forecast == "constant_velocity"
        else cache.pdm_closed_poses_with(forecast, version)
    )
    return absolute_to_relative(cache.ego[:3], full[5 : 5 * PLAN_POSES + 1 : 5])
