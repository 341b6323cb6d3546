"""Rule-based planners: constant velocity (NAVSIM's ConstantVelocityAgent, from the observation
alone), log replay of the human future, and PDM-Closed (envs' reference planner)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from navplan.data.constants import PLAN_INTERVAL_S, PLAN_POSES
from navplan.data.scene import Scene
from navplan.policies.base import ObsBatch, Policy, batch_size
from navplan.scoring.cache import ScoringCache
from navplan.scoring.planning.baselines import human_plan, pdm_closed_plan


class ConstantVelocityPolicy(Policy):
    """Straight ahead (heading 0) at |v| of the current frame: poses ((i + 1) 0.5 |v|, 0, 0)."""

    name = "constant_velocity"

    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        status = np.asarray(obs_batch["ego_status"], dtype=np.float64)
        speed = np.hypot(status[:, 4], status[:, 5])  # ego_status = command one-hot (4), vx, vy, ax, ay
        plans = np.zeros((batch_size(obs_batch), PLAN_POSES, 3))
        plans[:, :, 0] = speed[:, None] * (np.arange(PLAN_POSES) + 1) * PLAN_INTERVAL_S
        return plans


class LogReplayPolicy(Policy):
    """NAVSIM's HumanAgent: the logged future of the true scene."""

    name = "human"
    requires_scene = True

    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        return np.stack([human_plan(scene) for scene in self._scenes(obs_batch, scenes)])


class PDMClosedPolicy(Policy):
    """PDM-Closed on the true scene (its own constant-velocity forecast, 15 proposals)."""

    name = "pdm_closed"
    requires_scene = True

    def __init__(self, version: str = "v1"):
        self.version = version

    def plan(self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None) -> np.ndarray:
        return np.stack(
            [pdm_closed_plan(ScoringCache(scene), self.version) for scene in self._scenes(obs_batch, scenes)]
        )


RULE_BASED = {"constant_velocity": ConstantVelocityPolicy, "human": LogReplayPolicy, "pdm_closed": PDMClosedPolicy}
