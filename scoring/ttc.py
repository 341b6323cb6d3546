"""TTC, time to collision within bound (`PDMScorer._calculate_ttc`).

The ego box at step k is pushed forward at constant speed along its heading for 0, 0.3, 0.6 and
0.9 s and tested against the agents at step k + j; a hit ahead (or, when in multiple lanes,
off-road or in an intersection, anywhere but behind) sets TTC = 0. Other hits are ignored from
then on, as upstream's per-plan ignore list does.
"""

from __future__ import annotations

import numba
import numpy as np

from navplan.data.constants import (
    AGENT_AHEAD_DEG,
    AGENT_BEHIND_DEG,
    SIM_DT,
    TTC_FUTURE_STEPS,
    TTC_STOPPED_SPEED,
)
from navplan.data.geometry import PoseIndex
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

_AHEAD = np.deg2rad(AGENT_AHEAD_DEG)
_BEHIND = np.deg2rad(AGENT_BEHIND_DEG)
_OFFSETS = np.array(TTC_FUTURE_STEPS, dtype=np.int64)


def time_to_collision(ego_corners, ego_states, risky_area, observation, last_step: int, ego_circles=None):
    """(TTC [K], first step of a hit [K]) of ego boxes [K, S, 4, 2] (`ego_circles` as in NC)."""
    corners, circles, centers, valid, windows = observation.grouped(int(_OFFSETS[-1]))
    return _ttc(
        ego_corners,
        box_circles(ego_corners) if ego_circles is None else ego_circles,
        ego_states,
        risky_area,
        corners,
        circles,
        centers,
        valid,
        windows,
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
    windows,
    offsets,
    last_step,
):
    """risky_area [K, S]: multiple lanes, off-road, or rear axle in an intersection.

    Steps go in windows of CULL_CHUNK: an agent whose boxes over the window's steps (plus the
    projection's reach) stay clear of the box swept by the ego's projected boxes is skipped for
    the window; it could not be hit there, so the ignore list and the scores are unchanged. A plan
    stops at the end of the step of its first hit, which fixes both its score and its step."""
    k_plans = ego_corners.shape[0]
    n_agents = agent_corners.shape[1]
    scores = np.ones(k_plans)
    times = np.full(k_plans, np.inf)
    moved = np.zeros((4, 2))
    reach = offsets[offsets.shape[0] - 1]
    max_delta = reach * SIM_DT
    candidates = np.empty(n_agents, np.int64)
    for p in range(k_plans):
        g = p if agent_corners.shape[0] > 1 else 0  # the plan's own agents, or everyone's
        ignored = np.zeros(n_agents, dtype=np.bool_)
        for k0 in range(0, last_step + 1, CULL_CHUNK):
            if scores[p] == 0.0:
                break  # the first hit set the score and its step: nothing later changes either
            k1 = min(k0 + CULL_CHUNK, last_step + 1)
            xmin = ymin = np.inf
            xmax = ymax = -np.inf
            for k in range(k0, k1):
                speed = np.hypot(ego_states[p, k, S.VELOCITY_X], ego_states[p, k, S.VELOCITY_Y])
                heading = ego_states[p, k, S.HEADING]
                dx, dy = np.cos(heading) * speed * max_delta, np.sin(heading) * speed * max_delta
                for c in range(4):
                    x, y = ego_corners[p, k, c, PoseIndex.X], ego_corners[p, k, c, PoseIndex.Y]
                    xmin, xmax = min(xmin, x, x + dx), max(xmax, x, x + dx)
                    ymin, ymax = min(ymin, y, y + dy), max(ymax, y, y + dy)
            xmin, ymin, xmax, ymax = xmin - CULL_SLACK, ymin - CULL_SLACK, xmax + CULL_SLACK, ymax + CULL_SLACK
            n_candidates = 0
            for a in range(n_agents):
                if boxes_overlap(windows[g, a, k0 // CULL_CHUNK], xmin, ymin, xmax, ymax):
                    candidates[n_candidates] = a
                    n_candidates += 1
            if n_candidates == 0:
                continue
            for k in range(k0, k1):
                if scores[p] == 0.0:
                    break
                vx, vy = ego_states[p, k, S.VELOCITY_X], ego_states[p, k, S.VELOCITY_Y]
                speed = np.hypot(vx, vy)
                if speed < TTC_STOPPED_SPEED:
                    continue
                heading = ego_states[p, k, S.HEADING]
                dx, dy = np.cos(heading) * speed, np.sin(heading) * speed
                for j in range(offsets.shape[0]):
                    delta = offsets[j] * SIM_DT
                    kk = k + offsets[j]
                    for c in range(4):
                        moved[c, PoseIndex.X] = ego_corners[p, k, c, PoseIndex.X] + dx * delta
                        moved[c, PoseIndex.Y] = ego_corners[p, k, c, PoseIndex.Y] + dy * delta
                    ecx = ego_circles[p, k, Circle.X] + dx * delta
                    ecy = ego_circles[p, k, Circle.Y] + dy * delta
                    er = ego_circles[p, k, Circle.RADIUS]
                    for i in range(n_candidates):
                        a = candidates[i]
                        if ignored[a] or not agent_valid[g, a, kk]:
                            continue
                        reach_a = er + agent_circles[g, a, kk, Circle.RADIUS]
                        if (ecx - agent_circles[g, a, kk, Circle.X]) ** 2 + (
                            ecy - agent_circles[g, a, kk, Circle.Y]
                        ) ** 2 > (reach_a * reach_a):
                            continue
                        box = agent_corners[g, a, kk]
                        if not convex_intersects(moved, box):
                            continue
                        angle = relative_angle(
                            ego_states[p, k, S.X],
                            ego_states[p, k, S.Y],
                            heading,
                            agent_centers[g, a, kk, PoseIndex.X],
                            agent_centers[g, a, kk, PoseIndex.Y],
                        )
                        if angle < _AHEAD or (risky_area[p, k] and not angle > _BEHIND):
                            scores[p] = 0.0
                            times[p] = min(times[p], k)
                        else:
                            ignored[a] = True
    return scores, times
