"""NAVSIM v2.2's reactive traffic policy, as its config sets it
(`navsim/planning/script/config/common/traffic_agents_policy/navsim_IDM_traffic_agents.yaml`)."""

from __future__ import annotations

import os
from dataclasses import dataclass

NON_REACTIVE, REACTIVE = "non_reactive", "reactive"
TRAFFIC_AGENTS = (NON_REACTIVE, REACTIVE)
"""NAVSIM's two policies: agents replay their logs, or vehicles follow their lanes with IDM."""


@dataclass(frozen=True)
class IdmParameters:
    target_velocity: float = 10.0  # m/s, where a lane has no speed limit
    min_gap_to_lead_agent: float = 1.0  # m
    headway_time: float = 1.5  # s
    accel_max: float = 1.0  # m/s^2
    decel_max: float = 2.0  # m/s^2 (positive)
    radius: float = 100.0  # m: agents farther from the ego's rear axle are removed
    snap_threshold: float = 3.0  # m: `idm_snap_threshold`, farthest a vehicle is moved onto its lane
    stationary_speed: float = 0.1  # m/s: a parked vehicle off the lanes stays (`add_open_loop_parked_vehicles`)
    heading_chord: float = 0.5  # m: nuPlan's `distance_for_heading_estimation` on a baseline path


NAVSIM_IDM = IdmParameters()


def check_cache_lanes_available(argument: str) -> None:
    """Reactive traffic on NAVSIM metric caches reads each cache's nuPlan map, as NAVSIM does: a
    ValueError naming `argument` before any scene is scored where no map root is set."""
    if not os.environ.get("NUPLAN_MAPS_ROOT"):
        raise ValueError(
            f"{argument}='reactive' on NAVSIM metric caches: the vehicles follow the lanes of each cache's nuPlan "
            "map, which a cache does not hold; set NUPLAN_MAPS_ROOT, or score among log replay (non_reactive)"
        )


def check_traffic_agents(value: str, version: str | None = None) -> str:
    """The policy name, or a ValueError naming the argument; reactive agents exist in NAVSIM v2 only."""
    if value not in TRAFFIC_AGENTS:
        raise ValueError(f"traffic_agents: expected one of {list(TRAFFIC_AGENTS)}, got {value!r}")
    if value == REACTIVE and version == "v1":
        raise ValueError("traffic_agents='reactive' is NAVSIM v2.2's policy; NAVSIM v1.1 scores log replay only")
    return value
