"""What the PDM scorer would say about each candidate if the observed agents kept their current
velocity (or, `constant_acceleration`, the speed change their history shows): the scorer's own metrics
(NC, DAC, DDC, TTC, C, progress) on the LQR rollout of the plan, against PDM-Closed's forecast of the
agents the observation shows.

This is PDM-Closed's way of judging its proposals, given to the learned scorer as input: the
forecast is built from the observation's agents only (occluded or far agents stay unseen), the
map and route from the scene, so nothing of the logged future reaches the scorer. The rollout
is the one the true scorer runs (one batched rollout for all plans, `rollout_many`), so plans the
controller cannot follow are judged as driven.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from navplan.data.constants import AGENT_CATEGORIES, AGENT_HISTORY_TIMES
from navplan.data.geometry import relative_to_absolute
from navplan.data.scene import Scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.comfort import is_comfortable_v1
from navplan.scoring.metric_table import metric_names
from navplan.scoring.metrics import plan_metrics
from navplan.scoring.pdm_observation import FORECASTS, PlannerObservation, constant_velocity_forecast
from navplan.scoring.scorer import rollout_many

FORECAST_FEATURES = tuple(name for name in metric_names("v1") if name != "EP") + ("progress",)
"""PDM-Closed's metrics of the plan against the forecast, and its raw progress (EP needs a batch)."""
PROGRESS_SCALE = 50.0  # m: raw progress along the centreline is divided by this
_CACHES: OrderedDict[int, ScoringCache] = OrderedDict()


def scoring_cache(scene: Scene | ScoringCache) -> ScoringCache:
    """The scene's map / route cache, reused while the same scene object comes back (DualDrive asks
    once for the fast plan and again for the candidates)."""
    if isinstance(scene, ScoringCache):
        return scene
    cached = _CACHES.get(id(scene))
    if cached is not None and cached.scene is scene:
        _CACHES.move_to_end(id(scene))
        return cached
    cache = ScoringCache(scene)
    _CACHES[id(scene)] = cache
    while len(_CACHES) > 64:
        _CACHES.popitem(last=False)
    return cache


def observed_accelerations(agents: np.ndarray, history: np.ndarray, history_mask: np.ndarray) -> np.ndarray:
    """[N] each observed agent's speed change per second from its last two history keyframes (positions
    only: their mean speed, half-way between them) to its speed now; 0 where either keyframe is missing."""
    (t0, t1) = AGENT_HISTORY_TIMES[-2:]
    past = np.hypot(*(history[:, -1, :2] - history[:, -2, :2]).T) / (t1 - t0)
    now = np.hypot(agents[:, 4], agents[:, 5])
    known = (history_mask[:, -1] > 0.5) & (history_mask[:, -2] > 0.5)
    return np.where(known, (now - past) / (0.0 - (t0 + t1) / 2), 0.0)


def observed_forecast(
    cache: ScoringCache, agents: np.ndarray, mask: np.ndarray, accelerations: np.ndarray | None = None
) -> PlannerObservation:
    """PDM-Closed's forecast of the observation's agents ([N, 15] ego-frame rows, mask [N]); with
    `accelerations` [N] (`observed_accelerations`) each changes speed at that rate until it stops."""
    rows = agents[mask > 0.5]
    ego = cache.ego
    heading = np.arctan2(rows[:, 3], rows[:, 2])
    poses = relative_to_absolute(ego[:3], np.stack([rows[:, 0], rows[:, 1], heading], axis=-1))
    c, s = np.cos(ego[2]), np.sin(ego[2])
    velocities = np.stack([c * rows[:, 4] - s * rows[:, 5], s * rows[:, 4] + c * rows[:, 5]], axis=-1)
    category = np.argmax(rows[:, 8:], axis=1) if len(rows) else np.zeros(0, int)
    is_agent = np.isin(category, list(AGENT_CATEGORIES))
    ids = tuple(f"observed_{i}" for i in range(len(rows)))
    a = None if accelerations is None else accelerations[mask > 0.5]
    return constant_velocity_forecast(
        poses, velocities, rows[:, 6:8], is_agent, ids, ego, cache.red_lights_now, accelerations=a
    )


def forecast_features(
    obs_batch: dict, scenes: Sequence[Scene | ScoringCache], plans: np.ndarray, model: str = "constant_velocity"
) -> np.ndarray:
    """plans [B, C, 8, 3] -> [B, C, 6]: FORECAST_FEATURES of each plan (v1 metrics) on its scene, against
    the observed agents forecast by `model` (`pdm_observation.FORECASTS`)."""
    if model not in FORECASTS:
        raise ValueError(f"forecast model must be one of {FORECASTS}, got {model!r}")
    plans = np.asarray(plans, dtype=np.float64)
    if len(scenes) != len(plans):
        raise ValueError(
            f"forecast features need one scene per observation: {len(scenes)} scenes for {len(plans)} plan sets"
        )
    out = np.zeros((*plans.shape[:2], len(FORECAST_FEATURES)))
    caches = [scoring_cache(scene) for scene in scenes]
    states, bounds = rollout_many(caches, list(plans))  # one rollout and one comfort pass for every plan
    comfort = is_comfortable_v1(states)
    for i, cache in enumerate(caches):
        agents, mask = np.asarray(obs_batch["agents"][i]), np.asarray(obs_batch["agents_mask"][i])
        accelerations = None
        if model == "constant_acceleration":
            history, seen = np.asarray(obs_batch["agents_history"][i]), np.asarray(obs_batch["agents_history_mask"][i])
            accelerations = observed_accelerations(agents, history, seen)
        forecast = observed_forecast(cache, agents, mask, accelerations)
        rows = slice(bounds[i], bounds[i + 1])
        metrics = plan_metrics(states[rows], cache.forecast_context(forecast, "v1"), "v1", comfort[rows])
        out[i, :, :5] = np.stack([metrics[name] for name in FORECAST_FEATURES[:5]], axis=-1)
        out[i, :, 5] = np.clip(metrics["raw_progress"] / PROGRESS_SCALE, -1.0, 2.0)
    return out
