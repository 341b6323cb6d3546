"""TTC, time to collision within bound (`PDMScorer._calculate_ttc`).

The ego box at step k is pushed forward at constant speed along its heading for 0, 0.3, 0.6 and
0.9 s and tested against the agents at step k + j; a hit ahead (or, when in multiple lanes,
off-road or in an intersection, anywhere but behind) sets TTC = 0. Other hits are ignored from
then on, as upstream's per-plan ignore list does.
"""

from __future__ import annotations

import numba
import numpy as np

from navplan.envs.constants import (
    AGENT_AHEAD_DEG,
    AGENT_BEHIND_DEG,
    SIM_DT,
    TTC_FUTURE_STEPS,
    TTC_STOPPED_SPEED,
)
from navplan.envs.scoring.box_intersection import box_circles, convex_intersects, relative_angle

_AHEAD = np.deg2rad(AGENT_AHEAD_DEG)
_BEHIND = np.deg2rad(AGENT_BEHIND_DEG)
_OFFSETS = np.array(TTC_FUTURE_STEPS, dtype=np.int64)


def time_to_collision(ego_corners, ego_states, risky_area, observation, last_step: int):
    circles = box_circles(np.ascontiguousarray(observation.corners))
    ego_circles = box_circles(ego_corners)
    return _ttc(
        ego_corners,
        ego_circles,
        ego_states,
        risky_area,
        observation.corners,
        circles,
        observation.centers,
        observation.valid,
        _OFFSETS,
        last_step,
    )


@numba.njit(cache=True)
def _ttc(
    ego_corners,
    ego_circles,
    ego_states,
    risky_area,
    agent_corners,
    agent_circles,
    agent_centers,
    agent_valid,
    offsets,
    last_step,
):
    """risky_area [K, S]: multiple lanes, off-road, or rear axle in an intersection."""
    k_plans = ego_corners.shape[0]
    n_agents = agent_corners.shape[0]
    scores = np.ones(k_plans)
    times = np.full(k_plans, np.inf)
    moved = np.zeros((4, 2))
    for p in range(k_plans):
        ignored = np.zeros(n_agents, dtype=np.bool_)
        for k in range(last_step + 1):
            vx, vy = ego_states[p, k, 3], ego_states[p, k, 4]
            speed = np.hypot(vx, vy)
            heading = ego_states[p, k, 2]
            dx, dy = np.cos(heading) * speed, np.sin(heading) * speed
            for j in range(offsets.shape[0]):
                delta = offsets[j] * SIM_DT
                kk = k + offsets[j]
                for c in range(4):
                    moved[c, 0] = ego_corners[p, k, c, 0] + dx * delta
                    moved[c, 1] = ego_corners[p, k, c, 1] + dy * delta
                ecx = ego_circles[p, k, 0] + dx * delta
                ecy = ego_circles[p, k, 1] + dy * delta
                er = ego_circles[p, k, 2]
                for a in range(n_agents):
                    if ignored[a] or not agent_valid[a, kk] or speed < TTC_STOPPED_SPEED:
                        continue
                    reach = er + agent_circles[a, kk, 2]
                    if (ecx - agent_circles[a, kk, 0]) ** 2 + (ecy - agent_circles[a, kk, 1]) ** 2 > reach * reach:
                        continue
                    box = agent_corners[a, kk]
                    if not convex_intersects(moved, box):
                        continue
                    angle = relative_angle(
                        ego_states[p, k, 0],
                        ego_states[p, k, 1],
                        heading,
                        agent_centers[a, kk, 0],
                        agent_centers[a, kk, 1],
                    )
                    if angle < _AHEAD or (risky_area[p, k] and not angle > _BEHIND):
                        scores[p] = 0.0
                        times[p] = min(times[p], k)
                    else:
                        ignored[a] = True
    return scores, times
