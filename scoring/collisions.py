"""NC, no at-fault collisions (`PDMScorer._calculate_no_at_fault_collision`, `get_collision_type`).

Per plan the contacts are walked in time order with upstream's ignore list: a track met in a
not-at-fault way is ignored from then on; at-fault contacts keep the worst score (0 for agents,
0.5 for static objects) and the first time.
"""

from __future__ import annotations

import numba
import numpy as np

from navplan.data.constants import AGENT_BEHIND_DEG, COLLISION_STOPPED_SPEED
from navplan.data.geometry import BoxIndex, PoseIndex
from navplan.scoring.box_intersection import (
    CULL_CHUNK,
    CULL_SLACK,
    Circle,
    box_circles,
    boxes_overlap,
    convex_intersects,
    relative_angle,
)
from navplan.scoring.simulation.state_index import StateIndex as S

_BEHIND = np.deg2rad(AGENT_BEHIND_DEG)


def no_at_fault_collisions(ego_corners, ego_states, lateral_at_fault, observation, ego_circles=None):
    """(NC [K], first at-fault step [K]) of ego boxes [K, S, 4, 2] against the observation's agents,
    shared by every plan or each plan's own (`PlanAgents`) (`ego_circles`: their `box_circles` where
    the caller has them)."""
    corners, circles, centers, valid, windows = observation.grouped(0)
    return _nc(
        ego_corners,
        box_circles(ego_corners) if ego_circles is None else ego_circles,
        ego_states,
        lateral_at_fault,
        corners,
        circles,
        centers,
        valid,
        windows,
        observation.is_agent,
        observation.is_stopped,
    )


@numba.njit(cache=True)
def _nc(
    ego_corners,
    ego_circles,
    ego_states,
    lateral_at_fault,
    agent_corners,
    agent_circles,
    agent_centers,
    agent_valid,
    windows,
    is_agent,
    is_stopped,
):
    """ego_corners [K, S, 4, 2]; ego_states [K, S, 11]; lateral_at_fault [K, S] (multiple lanes or
    off-road); agents [A, >=S, ...]. Returns (score [K], first at-fault step [K], inf if none).

    Agents whose boxes stay clear of the ego's over a window of CULL_CHUNK steps are skipped there
    (they cannot touch it), as in the TTC test."""
    k_plans, steps = ego_corners.shape[0], ego_corners.shape[1]
    n_agents = agent_corners.shape[1]
    scores = np.ones(k_plans)
    times = np.full(k_plans, np.inf)
    segment = np.zeros((2, 2))
    candidates = np.empty(n_agents, np.int64)
    for p in range(k_plans):
        g = p if agent_corners.shape[0] > 1 else 0  # the plan's own agents, or everyone's
        ignored = np.zeros(n_agents, dtype=np.bool_)
        for k in range(steps):
            if scores[p] == 0.0:
                break  # the worst score and the first at-fault step are both set: nothing later changes
            if k % CULL_CHUNK == 0:
                xmin = ymin = np.inf
                xmax = ymax = -np.inf
                for kk in range(k, min(k + CULL_CHUNK, steps)):
                    for c in range(4):
                        x, y = ego_corners[p, kk, c, PoseIndex.X], ego_corners[p, kk, c, PoseIndex.Y]
                        xmin, xmax = min(xmin, x), max(xmax, x)
                        ymin, ymax = min(ymin, y), max(ymax, y)
                n_candidates = 0
                for a in range(n_agents):
                    if boxes_overlap(
                        windows[g, a, k // CULL_CHUNK],
                        xmin - CULL_SLACK,
                        ymin - CULL_SLACK,
                        xmax + CULL_SLACK,
                        ymax + CULL_SLACK,
                    ):
                        candidates[n_candidates] = a
                        n_candidates += 1
            ego = ego_corners[p, k]
            for i in range(n_candidates):
                a = candidates[i]
                if ignored[a] or not agent_valid[g, a, k]:
                    continue
                reach = ego_circles[p, k, Circle.RADIUS] + agent_circles[g, a, k, Circle.RADIUS]
                if (ego_circles[p, k, Circle.X] - agent_circles[g, a, k, Circle.X]) ** 2 + (
                    ego_circles[p, k, Circle.Y] - agent_circles[g, a, k, Circle.Y]
                ) ** 2 > reach * reach:
                    continue
                box = agent_corners[g, a, k]
                if not convex_intersects(ego, box):
                    continue
                speed = np.hypot(ego_states[p, k, S.VELOCITY_X], ego_states[p, k, S.VELOCITY_Y])
                if speed <= COLLISION_STOPPED_SPEED:
                    at_fault = False
                elif is_stopped[a]:
                    at_fault = True
                elif (
                    relative_angle(
                        ego_states[p, k, S.X],
                        ego_states[p, k, S.Y],
                        ego_states[p, k, S.HEADING],
                        agent_centers[g, a, k, PoseIndex.X],
                        agent_centers[g, a, k, PoseIndex.Y],
                    )
                    > _BEHIND
                ):
                    at_fault = False
                else:
                    segment[0] = ego[BoxIndex.FRONT_LEFT]  # the ego's front edge
                    segment[1] = ego[BoxIndex.FRONT_RIGHT]
                    if convex_intersects(segment, box):
                        at_fault = True
                    else:
                        at_fault = lateral_at_fault[p, k]
                if at_fault:
                    scores[p] = min(scores[p], 0.0 if is_agent[a] else 0.5)
                    times[p] = min(times[p], k)
                else:
                    ignored[a] = True
    return scores, times
