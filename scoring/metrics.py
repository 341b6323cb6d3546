"""All per-plan metrics of NAVSIM's `PDMScorer` on simulated states, for v1 and v2: one measure per
metric in `MEASURES`, which the table (`metric_table.METRICS`) names.

This is the stage both the candidate scorer and PDM-Closed's proposal scorer share; EP's normalisation
is `scoring.scorer`'s, the aggregation into PDMS / EPDMS `metric_table.aggregate`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from navplan.data.geometry import BOX_CORNERS, BoxIndex, ego_boxes
from navplan.scoring.box_intersection import box_circles
from navplan.scoring.collisions import no_at_fault_collisions
from navplan.scoring.comfort import is_comfortable_v1, is_comfortable_v2
from navplan.scoring.drivable_area import drivable_area_compliance
from navplan.scoring.drivable_map import DrivableMap
from navplan.scoring.driving_direction import driving_direction_compliance
from navplan.scoring.ego_area import EgoArea, ego_area
from navplan.scoring.lane_keeping import lane_keeping
from navplan.scoring.metric_table import MEASURED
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


@dataclass(frozen=True)
class PlanFrame:
    """One batch of rollouts on one scene and what several measures share, each computed once: the
    ego boxes, where they stand on the map, and the two metrics that read the agents."""

    states: np.ndarray  # [K, 41, 11]
    coords: np.ndarray  # [K, 41, 5, 2]: the box corners and centre (`BoxIndex`)
    area: EgoArea
    ctx: MetricContext
    version: str
    centres: np.ndarray  # [K, 41, 2]: the boxes' centres
    nc: np.ndarray
    ttc: np.ndarray
    comfort: np.ndarray | None = None  # v1's C where the caller computed it for a larger batch


def _no_at_fault_collisions(frame: PlanFrame) -> np.ndarray:
    return frame.nc


def _drivable_area(frame: PlanFrame) -> np.ndarray:
    return drivable_area_compliance(frame.area.non_drivable)


def _driving_direction(frame: PlanFrame) -> np.ndarray:
    oncoming = frame.area.oncoming  # v2.2 leaves out the steps whose centre is in an intersection
    if frame.version == "v2":
        oncoming = oncoming & ~frame.area.center_in_intersection
    return driving_direction_compliance(frame.centres, oncoming)


def _traffic_lights(frame: PlanFrame) -> np.ndarray:
    return traffic_light_compliance(frame.coords, list(frame.ctx.red_lights))


def _raw_progress(frame: PlanFrame) -> np.ndarray:
    return raw_progress(frame.ctx.centerline, frame.centres)


def _time_to_collision(frame: PlanFrame) -> np.ndarray:
    return frame.ttc


def _comfort(frame: PlanFrame) -> np.ndarray:
    return is_comfortable_v1(frame.states) if frame.comfort is None else frame.comfort


def _lane_keeping(frame: PlanFrame) -> np.ndarray:
    return lane_keeping(frame.ctx.centerline, frame.centres, frame.area.center_in_intersection)


def _history_comfort(frame: PlanFrame) -> np.ndarray:
    history, states = frame.ctx.history, frame.states
    if history is None or len(history) == 0:
        return np.ones(len(states))
    return is_comfortable_v2(np.concatenate([np.broadcast_to(history, (len(states),) + history.shape), states], axis=1))


MEASURES: dict[str, Callable[[PlanFrame], np.ndarray]] = {
    "no_at_fault_collisions": _no_at_fault_collisions,
    "drivable_area": _drivable_area,
    "driving_direction": _driving_direction,
    "traffic_lights": _traffic_lights,
    "raw_progress": _raw_progress,
    "time_to_collision": _time_to_collision,
    "comfort": _comfort,
    "lane_keeping": _lane_keeping,
    "history_comfort": _history_comfort,
}
"""measure name -> its per-plan values [K] from a `PlanFrame`; each `Metric.measure` names one."""


def plan_metrics(
    states: np.ndarray,
    ctx: MetricContext,
    version: str,
    comfort: np.ndarray | None = None,
    coords: np.ndarray | None = None,
    area: EgoArea | None = None,
    plan_agents: PlanAgents | None = None,
) -> dict[str, np.ndarray]:
    """states [K, 41, 11] -> raw metric arrays [K] of every metric the version measures per plan
    (under `Metric.key`: EP unnormalised as `raw_progress`), and the first at-fault collision and TTC
    steps.

    `comfort` (v1's C) and `coords` (`ego_boxes(states)`) where the caller computed them for a
    larger batch: neither needs the scene. `area` where the caller tested the same states on the
    same map for the other version (v1 and v2 share the map, the route and so the ego area).
    `plan_agents` (`PlanAgents`): each plan's own agents where traffic reacts to the plan (NC and TTC
    read them), else every plan meets `ctx.observation`."""
    coords = ego_boxes(states) if coords is None else coords
    if area is None:
        area = ego_area(coords, states[..., S.X : S.Y + 1], ctx.drivable, ctx.route_lane_ids)
    boxes = np.ascontiguousarray(coords[:, :, BOX_CORNERS])
    circles = box_circles(boxes)
    at_fault_lateral = area.multiple_lanes | area.non_drivable
    risky = at_fault_lateral | area.rear_axle_in_intersection
    agents = ctx.observation if plan_agents is None else plan_agents
    if plan_agents is not None and len(plan_agents) != len(states):
        raise ValueError(f"plan_agents: expected the agents of {len(states)} plans, got {len(plan_agents)}")
    nc, nc_time, ttc, ttc_time = agent_metrics(
        boxes, circles, states, at_fault_lateral, risky, agents, ctx.ttc_last_step
    )
    frame = PlanFrame(states, coords, area, ctx, version, coords[:, :, BoxIndex.CENTER], nc, ttc, comfort)
    out = {metric.key: MEASURES[metric.measure](frame) for metric in MEASURED[version]}
    out["collision_step"], out["ttc_step"] = nc_time, ttc_time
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
