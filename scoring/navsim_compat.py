"""NAVSIM's own score layout, for code written against NAVSIM: K trajectories of one metric-cache entry
scored into a pandas DataFrame with NAVSIM's column names, one row per trajectory.

An RL repository that rewards with NAVSIM's `pdm_score` (one call per trajectory, a fresh unpickle of
the cache each time) swaps it for one call per group:

    cache = load_metric_cache("metric_cache/<log>/<type>/<token>/metric_cache.pkl")   # once per scene
    frame = pdm_score(cache, trajectories)            # trajectories [G, 8, 3], NAVSIM's Trajectory.poses
    rewards = frame["score"].to_numpy()               # PDMS (a v1.x cache) or EPDMS (v2.x)

Columns: v1 as navsim v1.1's `PDMResults` (`no_at_fault_collisions`, `drivable_area_compliance`,
`ego_progress`, `time_to_collision_within_bound`, `comfort`, `driving_direction_compliance`, `score`);
v2 as the rows of v2.2's `pdm_score` (its `PDMResults`: the eight sub-scores with the human filter
applied, `multiplicative_metrics_prod`, `weighted_metrics` with EC's slot 0, `weighted_metrics_array`,
and `pdm_score`, the scorer's own score before the filter and without EC, stale as NAVSIM leaves it),
then the one-stage run's `two_frame_extended_comfort` and `score` (EPDMS). `two_frame_extended_comfort`
is NaN (and `score` weighs over 14) unless the trajectories planned at the previous frame are given.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from navplan.data.scene import Scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score

V1_COLUMNS = {
    "NC": "no_at_fault_collisions",
    "DAC": "drivable_area_compliance",
    "EP": "ego_progress",
    "TTC": "time_to_collision_within_bound",
    "C": "comfort",
    "DDC": "driving_direction_compliance",
    "PDMS": "score",
}
"""navsim v1.1 `PDMResults`, in its field order."""
V2_COLUMNS = {
    "NC": "no_at_fault_collisions",
    "DAC": "drivable_area_compliance",
    "DDC": "driving_direction_compliance",
    "TLC": "traffic_light_compliance",
    "EP": "ego_progress",
    "TTC": "time_to_collision_within_bound",
    "LK": "lane_keeping",
    "HC": "history_comfort",
}
"""navsim v2.2 `PDMResults` sub-scores; the frame adds its other fields and the one-stage run's columns."""
V2_EXTRA = (
    "multiplicative_metrics_prod",
    "weighted_metrics",
    "weighted_metrics_array",
    "pdm_score",
    "two_frame_extended_comfort",
    "score",
)
WEIGHTS_V2 = (5.0, 5.0, 2.0, 2.0, 2.0)  # pdm_scorer.yaml: EP, TTC, LK, HC, EC
COLUMNS = {"v1": V1_COLUMNS, "v2": V2_COLUMNS}


def load_metric_cache(path: str | Path) -> ScoringCache:
    """A `metric_cache.pkl` read once into a scoring cache that every later `pdm_score` call reuses."""
    from navplan.data.metric_cache import read_metric_cache

    return ScoringCache(read_metric_cache(path))


def pdm_score(
    cache: str | Path | Scene | ScoringCache,
    trajectories,
    version: str | None = None,
    previous_trajectories=None,
    human_filter: bool = True,
) -> pd.DataFrame:
    """Scores of trajectories [K, 8, 3] (ego frame, 0.5 s apart) in NAVSIM's columns, one row each.

    `cache`: a metric cache path, or a scene / scoring cache of any source (then `version` is needed
    unless it came from a cache). `previous_trajectories` [K, 8, 3]: each trajectory's plan at the
    previous frame, in that frame's ego frame (v2 EC)."""
    if isinstance(cache, (str, Path)):
        cache = load_metric_cache(cache)
    elif isinstance(cache, Scene):
        cache = ScoringCache(cache)
    if version is None:
        if cache.inputs is None:
            raise ValueError("version: give 'v1' or 'v2' for a scene that does not come from a metric cache")
        version = cache.inputs.version
    if version == "v1" and previous_trajectories is not None:
        raise ValueError("previous_trajectories: v1 has no two-frame comfort; they are a v2 input")
    result = score(cache, trajectories, version, previous_plans=previous_trajectories, human_filter=human_filter)
    frame = pd.DataFrame({column: getattr(result, name) for name, column in COLUMNS[version].items()})
    if version == "v1":
        return frame
    # pdm_score is the scorer's own, before the human filter and without EC (NAVSIM's row keeps it stale)
    reuse = not human_filter and previous_trajectories is None
    unfiltered = result if reuse else score(cache, trajectories, "v2", human_filter=False)
    frame["multiplicative_metrics_prod"] = result.NC * result.DAC * result.DDC * result.TLC
    frame["weighted_metrics"] = [
        [ep, ttc, lk, hc, 0.0] for ep, ttc, lk, hc in zip(result.EP, result.TTC, result.LK, result.HC, strict=True)
    ]
    frame["weighted_metrics_array"] = [list(WEIGHTS_V2) for _ in range(len(frame))]
    frame["pdm_score"] = unfiltered.EPDMS
    frame["two_frame_extended_comfort"] = result.EC
    frame["score"] = result.EPDMS
    return frame
