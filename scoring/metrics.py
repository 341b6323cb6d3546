"""All per-plan metrics of NAVSIM's `PDMScorer` on simulated states, for v1 and v2.

This is the stage both the candidate scorer and PDM-Closed's proposal scorer share; the
normalisation of EP and the aggregation into PDMS / EPDMS live in `scoring.scorer`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navplan.data.geometry import ego_boxes
from navplan.scoring.box_intersection import box_circles
from navplan.scoring.collisions import no_at_fault_collisions
from navplan.scoring.comfort import is_comfortable_v1, is_comfortable_v2
from navplan.scoring.drivable_area import drivable_area_compliance
from navplan.scoring.drivable_map import DrivableMap
from navplan.scoring.driving_direction import driving_direction_compliance
from navplan.scoring.ego_area import EgoArea, ego_area
from navplan.scoring.lane_keeping import lane_keeping
from navplan.scoring.observation import Observation
from navplan.scoring.progress import raw_progress
from navplan.scoring.route import Centerline
from navplan.scoring.simulation.state_index import StateIndex as S
from navplan.scoring.traffic.reactive import PlanAgents
from navplan.scoring.traffic_lights import traffic_light_compliance
from navplan.scoring.ttc import time_to_collision


@dataclass(frozen=True)
class MetricContext:
    """What the metrics read besides the plan: map, route, agents, lights, ego history."""

    drivable: DrivableMap
    route_lane_ids: frozenset
    centerline: Centerline
    observation: Observation
    ttc_last_step: int  # 40 (v1) or 31 (v2)
    red_lights: tuple = ()  # ((polygon, red [S]), ...), v2 only
    history: np.ndarray | None = None  # [H, 11] past states for v2 HC; None -> HC = 1


def plan_metrics(
    states: np.ndarray,
    ctx: MetricContext,
    version: str,
    comfort: np.ndarray | None = None,
    coords: np.ndarray | None = None,
    area: EgoArea | None = None,
    plan_agents: PlanAgents | None = None,
) -> dict[str, np.ndarray]:
    """states [K, 41, 11] -> raw metric arrays [K] (EP unnormalised as `raw_progress`).

    `comfort` (v1's C) and `coords` (`ego_boxes(states)`) where the caller computed them for a
    larger batch: neither needs the scene. `area` where the caller tested the same states on the
    same map for the other version (v1 and v2 share the map, the route and so the ego area).
    `plan_agents` (`PlanAgents`): each plan's own agents where traffic reacts to the plan (NC and TTC
    read them), else every plan meets `ctx.observation`."""
    coords = ego_boxes(states) if coords is None else coords
    if area is None:
        area = ego_area(coords, states[..., S.X : S.Y + 1], ctx.drivable, ctx.route_lane_ids)
    boxes = np.ascontiguousarray(coords[:, :, :4])
    circles = box_circles(boxes)
    at_fault_lateral = area.multiple_lanes | area.non_drivable
    risky = at_fault_lateral | area.rear_axle_in_intersection
    agents = ctx.observation if plan_agents is None else plan_agents
    if plan_agents is not None and len(plan_agents) != len(states):
        raise ValueError(f"plan_agents: expected the agents of {len(states)} plans, got {len(plan_agents)}")
    nc, nc_time, ttc, ttc_time = agent_metrics(
        boxes, circles, states, at_fault_lateral, risky, agents, ctx.ttc_last_step
    )
    oncoming = area.oncoming if version == "v1" else area.oncoming & ~area.center_in_intersection
    out = {
        "NC": nc,
        "DAC": drivable_area_compliance(area.non_drivable),
        "DDC": driving_direction_compliance(coords[:, :, 4], oncoming),
        "TTC": ttc,
        "raw_progress": raw_progress(ctx.centerline, coords[:, :, 4]),
        "collision_step": nc_time,
        "ttc_step": ttc_time,
    }
    if version == "v1":
        out["C"] = is_comfortable_v1(states) if comfort is None else comfort
        return out
    out["TLC"] = traffic_light_compliance(coords, list(ctx.red_lights))
    out["LK"] = lane_keeping(ctx.centerline, coords[:, :, 4], area.center_in_intersection)
    if ctx.history is None or len(ctx.history) == 0:
        out["HC"] = np.ones(len(states))
    else:
        padded = np.concatenate([np.broadcast_to(ctx.history, (len(states),) + ctx.history.shape), states], axis=1)
        out["HC"] = is_comfortable_v2(padded)
    return out


def agent_metrics(
    boxes: np.ndarray,
    circles: np.ndarray,
    states: np.ndarray,
    at_fault_lateral: np.ndarray,
    risky: np.ndarray,
    observation: Observation | PlanAgents,
    ttc_last_step: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(NC, first at-fault step, TTC, first TTC step), each [K], of ego boxes [K, S, 4, 2] against
    an `Observation` every plan meets or each plan's own `PlanAgents`: the metrics that read agents."""
    nc, nc_time = no_at_fault_collisions(boxes, states, at_fault_lateral, observation, circles)
    last = min(ttc_last_step, observation.steps - 1 - 9, states.shape[1] - 1)
    ttc, ttc_time = time_to_collision(boxes, states, risky, observation, last, circles)
    return nc, nc_time, ttc, ttc_time
