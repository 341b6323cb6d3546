"""A planning vocabulary scored on one scene: every sub-score of every version for N fixed trajectories.

Trajectory scorers in the Hydra-MDP / GTRS family learn from a vocabulary of N trajectories (4,096 to
16,384) scored on every training scene. Here the plans go through the scorer in batches (memory grows
with the batch, not with N), and v1 and v2 share what depends only on the plans and the map: the LQR
rollout, the ego boxes and the drivable-area point tests. Each plan is scored as `score` scores it
alone (EP normalised against PDM-Closed only), so the numbers are `score`'s, batch by batch.

EC (v2) pairs each vocabulary entry with itself planned at the previous frame (the same ego-frame
trajectory from the ego state 0.5 s before): the consistency a scorer sees when its pick does not
change between frames. It is NaN where the scene does not hold the previous ego state.
"""

from __future__ import annotations

import numpy as np

from navplan.data.constants import PLAN_INTERVAL_S, SIM_DT, SIM_STEPS
from navplan.data.geometry import ego_boxes
from navplan.scoring.cache import ScoringCache
from navplan.scoring.ego_area import ego_area
from navplan.scoring.metric_table import check_version, score_names
from navplan.scoring.metrics import plan_metrics
from navplan.scoring.scorer import check_plans, previous_frame_comfort, scores_of
from navplan.scoring.simulation.rollout import simulate_plans
from navplan.scoring.simulation.state_index import StateIndex as S
from navplan.scoring.traffic.parameters import NON_REACTIVE, REACTIVE, check_traffic_agents

BATCH = 2048
"""Plans rolled out and scored together: large enough that per-call costs vanish, small enough that
a batch's states, boxes and point tests stay within a few hundred MB."""


def check_vocabulary(vocab, name: str = "vocab") -> tuple[np.ndarray, float]:
    """(trajectories [N, T, 3] float64, their interval in s): T poses evenly covering NAVSIM's 4 s,
    e.g. 8 at 0.5 s (NAVSIM's `Trajectory`) or 40 at 0.1 s."""
    array = check_plans(vocab, name, poses=None)
    steps = array.shape[1]
    if SIM_STEPS % steps:
        raise ValueError(f"{name}: {steps} poses do not cover 4 s in whole 0.1 s steps (use 8, 10, 20 or 40 poses)")
    return array, PLAN_INTERVAL_S if steps == 8 else SIM_STEPS * SIM_DT / steps


def score_vocabulary(
    cache: ScoringCache,
    vocab,
    versions: tuple[str, ...] | None = None,
    batch: int = BATCH,
    human_filter: bool = True,
    traffic_agents: str = NON_REACTIVE,
) -> dict[str, dict[str, np.ndarray]]:
    """version -> sub-score name -> [N] for the vocabulary [N, T, 3] (ego frame) on one scene;
    `versions` default to every version the scene scores (a metric cache: its own). With
    `traffic_agents="reactive"` v2 scores each plan among traffic reacting to it (v1 replays logs)."""
    plans, interval = check_vocabulary(vocab)
    versions = cache.versions if versions is None else tuple(versions)
    for version in versions:
        check_version(version)
        cache.check_version(version)
    reactive = check_traffic_agents(traffic_agents, versions[0] if versions == ("v1",) else None) == REACTIVE
    n, t0 = len(plans), cache.scene.timestamp_us
    out = {v: {name: np.empty(n) for name in score_names(v)} for v in versions}
    for start in range(0, n, batch):
        part = plans[start : start + batch]
        states = simulate_plans(part, cache.initial_state, t0, interval)
        coords = ego_boxes(states)
        area = ego_area(coords, states[..., S.X : S.Y + 1], cache.drivable, frozenset(cache.route_lane_ids))
        ec = None
        if "v2" in versions and cache.previous_frame is not None:
            ec = previous_frame_comfort(cache, states, part, interval)
        agents = cache.traffic.plan_agents(states) if reactive and "v2" in versions else None
        for version in versions:
            mine = agents if version == "v2" else None
            metrics = plan_metrics(states, cache.context(version), version, coords=coords, area=area, plan_agents=mine)
            v2_ec = ec if version == "v2" else None
            scores = scores_of(cache, metrics, states, version, v2_ec, human_filter, mine)
            for name, values in out[version].items():
                values[start : start + len(part)] = getattr(scores, name)
    return out
