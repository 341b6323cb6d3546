"""The scoring cache of one scene (NAVSIM's metric cache): route, centreline, drivable map,
10 Hz agents, and the PDM-Closed reference rolled out and scored — built once, reused by every
`score` call, so scoring K plans costs K rollouts and nothing else.

A scene read from a NAVSIM metric cache brings these parts with it (`Scene.scoring_inputs`): they
are taken as the cache holds them, nothing is derived from its map and PDM-Closed is not planned.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely

from navplan.data.constants import (
    AGENT_CATEGORIES,
    COLLISION_STOPPED_SPEED,
    PLAN_POSES,
    SIM_STATES,
    SIM_STEPS,
    V2_TTC_LAST_STEP,
)
from navplan.data.geometry import ego_boxes, ego_corners, principal_value
from navplan.data.nuplan_map import SCENE_MAP_RADIUS, nuplan_lanes_near
from navplan.data.scene import PREVIOUS_FRAME_US, MapData, Scene, SceneError, ScoringInputs
from navplan.scoring.collisions import no_at_fault_collisions
from navplan.scoring.drivable_map import DrivableMap, build_drivable_map, drivable_map_of
from navplan.scoring.ego_area import ego_area
from navplan.scoring.metric_table import aggregate, multiplier_of
from navplan.scoring.metrics import MetricContext, plan_metrics
from navplan.scoring.observation import Observation, build_observation
from navplan.scoring.pdm_observation import PlannerObservation, planner_observation
from navplan.scoring.planning.pdm_closed import (
    ProposalUnroller,
    extend_best,
    make_proposals,
    unroll_proposals,
)
from navplan.scoring.progress import ego_progress
from navplan.scoring.route import Centerline, RouteGraph
from navplan.scoring.simulation.reference import (
    interpolate_linear,
    interpolate_poses,
    query_times_us,
)
from navplan.scoring.simulation.rollout import simulate_plans, simulate_references
from navplan.scoring.simulation.state_index import LOGGED_STATE_SIZE, STATE_SIZE
from navplan.scoring.simulation.state_index import StateIndex as S
from navplan.scoring.traffic.reactive import PlanAgents, ReactiveTraffic
from navplan.scoring.traffic_lights import red_light_polygons


@dataclass(frozen=True)
class Reference:
    """A rolled-out reference (PDM-Closed or the human) and its metrics under one version."""

    poses: np.ndarray  # [51, 3] planned poses at 0.1 s (global)
    states: np.ndarray  # [41, 11] simulated
    metrics: dict


class ScoringCache:
    """Everything `score` needs about a scene, computed lazily and kept."""

    def __init__(
        self, scene: Scene, pdm_closed: dict[str, np.ndarray] | None = None, agent_lanes: MapData | None = None
    ):
        """`pdm_closed`: PDM-Closed's 5 s poses [51, 3] per version ("v1", "v2") from a scene store,
        which skips its planning (the cache's one expensive part). `agent_lanes`: the map whose lanes
        reactive traffic follows, where it is not the scene's (a metric cache holds none)."""
        self.scene = scene
        self.ego = scene.ego
        self.inputs: ScoringInputs | None = scene.scoring_inputs
        self.initial_state = np.zeros(STATE_SIZE)
        """The state every rollout starts from: the logged ego (no steering) or a metric cache's full state."""
        self.initial_state[:LOGGED_STATE_SIZE] = self.ego
        if self.inputs is not None:
            self.initial_state = self.inputs.initial_state
        self._stored_pdm_closed = dict(pdm_closed or {})
        self._agent_lanes = agent_lanes

    @cached_property
    def graph(self) -> RouteGraph:
        return RouteGraph(self.scene.map)

    @property
    def versions(self) -> tuple[str, ...]:
        """The NAVSIM versions this scene scores: both, or a metric cache's own."""
        return ("v1", "v2") if self.inputs is None else (self.inputs.version,)

    def check_version(self, version: str) -> None:
        """A metric cache scores the NAVSIM version that wrote it: anything else is refused by name."""
        if self.inputs is not None and version != self.inputs.version:
            raise SceneError(
                f"scene {self.scene.token!r} comes from a NAVSIM {self.inputs.version} metric cache, which scores "
                f"{self.inputs.version} only (asked for {version})"
            )

    @cached_property
    def route_roadblock_ids(self) -> tuple[str, ...]:
        if self.inputs is not None:
            return ()  # a metric cache keeps the route's lanes, not its roadblocks
        return tuple(self.graph.correct_route(self.ego[:3], list(self.scene.route_roadblock_ids)))

    @cached_property
    def route_lane_ids(self) -> tuple[str, ...]:
        if self.inputs is not None:
            return self.inputs.route_lane_ids
        return tuple(self.graph.route_lane_ids(list(self.route_roadblock_ids)))

    @cached_property
    def drivable(self) -> DrivableMap:
        if self.inputs is not None:
            rings = self.inputs.drivable_polygons
            shapes = [shapely.Polygon(rings.ring(i)) for i in range(len(rings))]
            return drivable_map_of(list(self.inputs.drivable_ids), list(self.inputs.drivable_layers), shapes)
        center = ego_corners(np.array(self.ego[0]), np.array(self.ego[1]), np.array(self.ego[2]))[4]
        return build_drivable_map(self.scene.map, center)

    @cached_property
    def starting_lane(self) -> str | None:
        return self.graph.starting_lane(self.ego[:3], list(self.route_lane_ids), self.drivable)

    @cached_property
    def centerline(self) -> Centerline:
        if self.inputs is not None:
            return Centerline.from_states(self.inputs.centerline)
        if self.starting_lane is None:
            raise ValueError(f"scene {self.scene.token!r}: no on-route lane near the ego; cannot build a centreline")
        lanes = self.graph.dijkstra(self.starting_lane, list(self.route_roadblock_ids), list(self.route_lane_ids))
        return Centerline.from_states(self.graph.centerline_states(lanes))

    def observation(self, version: str) -> Observation:
        self.check_version(version)
        return self._observation_v1 if version == "v1" else self._observation_v2

    def _agents(self, horizon_s: float, drop: np.ndarray | None = None) -> Observation:
        if self.inputs is not None:
            return inputs_observation(self.scene, self.inputs, drop)
        return build_observation(self.scene, horizon_s=horizon_s, drop=drop)

    @cached_property
    def _observation_v1(self) -> Observation:
        return self._agents(5.0)

    @cached_property
    def _observation_v2(self) -> Observation:
        """v2 one-stage log replay drops tracks whose box meets the ego box at t = 0."""
        full = self._agents(4.0)
        ego_box = shapely.Polygon(ego_corners(np.array(self.ego[0]), np.array(self.ego[1]), np.array(self.ego[2]))[:4])
        drop = (
            full.valid[:, 0] & shapely.intersects(shapely.polygons(full.corners[:, 0]), ego_box)
            if self.scene.num_agents
            else None
        )
        return self._agents(4.0, drop=drop)

    @cached_property
    def red_lights(self) -> tuple:
        if self.inputs is not None:
            rings, on = self.inputs.red_light_polygons, self.inputs.red_light_on
            return tuple((shapely.Polygon(rings.ring(i)), on[i, :SIM_STATES]) for i in range(len(rings)))
        return tuple(red_light_polygons(self.scene, list(self.route_lane_ids), SIM_STATES))

    @cached_property
    def history_states(self) -> np.ndarray:
        """v2 HC padding: logged ego states interpolated at 0.1 s over [-1.5 s, 0), last one dropped."""
        if self.inputs is not None:
            return past_states(self.inputs.history_times_us, self.inputs.history_states)
        times_us = np.round(self.scene.ego_times * 1e6).astype(np.int64) + self.scene.timestamp_us
        states = np.zeros((len(times_us), STATE_SIZE))
        states[:, :LOGGED_STATE_SIZE] = self.scene.ego_states
        return past_states(times_us, states)

    @cached_property
    def previous_frame(self) -> tuple[np.ndarray, int] | None:
        """(ego state [11], time in us) of the previous frame, which EC's previous plans start from: a
        metric cache's logged state nearest 0.5 s before, or the scene's previous ego 0.5 s before;
        None where the scene holds neither."""
        if self.inputs is not None:
            return self.inputs.previous_frame(self.scene.timestamp_us)
        if self.scene.previous_ego is None:
            return None
        state = np.zeros(STATE_SIZE)
        state[:LOGGED_STATE_SIZE] = self.scene.previous_ego
        return state, self.scene.timestamp_us - PREVIOUS_FRAME_US

    @property
    def previous_state(self) -> np.ndarray | None:
        return None if self.previous_frame is None else self.previous_frame[0]

    def context(self, version: str, with_history: bool = True) -> MetricContext:
        """What the metrics read, built once per (version, with_history): every `score` call asks."""
        self.check_version(version)
        key = (version, with_history)
        contexts = self.__dict__.setdefault("_contexts", {})
        if key not in contexts:
            contexts[key] = self._build_context(version, with_history)
        return contexts[key]

    def _build_context(self, version: str, with_history: bool) -> MetricContext:
        return MetricContext(
            drivable=self.drivable,
            route_lane_ids=frozenset(self.route_lane_ids),
            centerline=self.centerline,
            observation=self.observation(version),
            ttc_last_step=SIM_STEPS if version == "v1" else V2_TTC_LAST_STEP,
            red_lights=self.red_lights if version == "v2" else (),
            history=self.history_states if (version == "v2" and with_history) else None,
        )

    def pdm_closed(self, version: str) -> Reference:
        self.check_version(version)
        return self._pdm_v1 if version == "v1" else self._pdm_v2

    @cached_property
    def _pdm_v1(self) -> Reference:
        return self._reference(self._plan_pdm_closed("v1"), "v1")

    @cached_property
    def _pdm_v2(self) -> Reference:
        return self._reference(self._plan_pdm_closed("v2"), "v2")

    def _reference(self, poses: np.ndarray, version: str) -> Reference:
        if self.inputs is not None:  # the cached trajectory at its own time points
            knots = self.inputs.pdm_closed_times_us
        else:
            knots = self.scene.timestamp_us + np.arange(len(poses), dtype=np.int64) * 100000
        reference = interpolate_poses(knots, poses[None], query_times_us(self.scene.timestamp_us))
        states = simulate_references(reference, self.initial_state)
        return Reference(poses, states[0], plan_metrics(states, self.context(version), version))

    def reference_best(self, version: str) -> float:
        """The PDM-Closed reference's masked progress: one side of each plan's EP normaliser."""
        cache = self.__dict__.setdefault("_reference_best", {})
        if version not in cache:
            metrics = self.pdm_closed(version).metrics
            cache[version] = float(metrics["raw_progress"][0] * multiplier_of(metrics, version)[0])
        return cache[version]

    def pdm_closed_poses(self, version: str) -> np.ndarray:
        """PDM-Closed's 5 s trajectory [51, 3] (global rear-axle poses at 0.1 s), as stored or planned."""
        return self.pdm_closed(version).poses

    def _plan_pdm_closed(self, version: str) -> np.ndarray:
        if self.inputs is not None:  # NAVSIM normalises EP by the cached trajectory; so do we
            return self.inputs.pdm_closed_poses
        if version in self._stored_pdm_closed:
            return np.asarray(self._stored_pdm_closed[version], dtype=np.float64)
        observation, unroller, states = self._pdm_proposals
        # the other version is planned: nothing else needs them
        if ("_pdm_v2" if version == "v1" else "_pdm_v1") in self.__dict__:
            del self.__dict__["_pdm_proposals"]
        return self._best_proposal(observation, unroller, states, version)

    def _best_proposal(self, observation, unroller, states, version: str) -> np.ndarray:
        """The proposal PDM-Closed's own scoring against its forecast ranks best, extended to 5 s."""
        scores = proposal_scores(plan_metrics(states, self.forecast_context(observation, version), version), version)
        return extend_best(unroller, int(np.argmax(scores)))

    def _proposals(self, forecast: str = "constant_velocity") -> tuple:
        """PDM-Closed's proposals unrolled over 4 s against its forecast and simulated: (observation,
        unroller, states)."""
        lane = self.graph.lanes[self.starting_lane]
        observation = planner_observation(self.scene, self.ego, self.red_lights_now, forecast=forecast)
        unroller = ProposalUnroller(make_proposals(self.centerline, lane.speed_limit_mps), observation, self.ego)
        return observation, unroller, simulate_references(unroll_proposals(unroller), self.ego)

    @cached_property
    def _pdm_proposals(self) -> tuple:
        """NAVSIM's PDM-Closed proposals, built once for v1 and v2, which differ only in how they score
        them (most of a plan's cost)."""
        return self._proposals()

    def pdm_closed_poses_with(self, forecast: str, version: str = "v1") -> np.ndarray:
        """PDM-Closed's 5 s trajectory [51, 3] planned against another forecast of the agents
        (`pdm_observation.FORECASTS`): a control of what its constant-velocity forecast costs it; never
        EP's normaliser."""
        self.check_version(version)
        return self._best_proposal(*self._proposals(forecast), version)

    @cached_property
    def red_lights_now(self) -> list:
        """[(token, polygon)] of the route's lanes whose light is red now (what PDM-Closed sees)."""
        lanes, route = self.graph.lanes, set(self.route_lane_ids)
        return [
            (f"red_light_{lid}", self.graph.lane_polygon(lid))
            for lid, red in zip(self.scene.traffic_light_ids, self.scene.traffic_light_red, strict=False)
            if red.size and red[0] and lid in route and lid in lanes
        ]

    def forecast_context(self, forecast: PlannerObservation, version: str) -> MetricContext:
        """The metrics' context with a forecast in place of the logged future: how PDM-Closed scores
        its proposals (red lights held for the whole horizon, no ego history)."""
        red = tuple((shape, np.ones(forecast.objects.steps, bool)) for _, shape in forecast.red_lights)
        return MetricContext(
            drivable=self.drivable,
            route_lane_ids=frozenset(self.route_lane_ids),
            centerline=self.centerline,
            observation=forecast.objects,
            ttc_last_step=SIM_STEPS if version == "v1" else V2_TTC_LAST_STEP,
            red_lights=red,
            history=None,
        )

    @cached_property
    def human(self) -> Reference | None:
        """The logged human future scored alone (v2 human filter); None for synthetic frames."""
        if self.scene.human_future is None or self.scene.frame_type != "original":
            return None
        states = simulate_plans(self.scene.human_future[None, :PLAN_POSES], self.initial_state, self.scene.timestamp_us)
        metrics = plan_metrics(states, self.context("v2", with_history=False), "v2")
        return Reference(self.scene.human_future, states[0], metrics)

    @cached_property
    def agent_lanes(self) -> MapData:
        """The lanes reactive traffic follows: the scene's map, or for a metric cache (which keeps only
        the map's name) the nuPlan map of that name under `NUPLAN_MAPS_ROOT`, as NAVSIM loads it."""
        if self._agent_lanes is not None:
            return self._agent_lanes
        if self.inputs is None:
            return self.scene.map
        try:
            return nuplan_lanes_near(self.scene.map_name, self.ego[:2], radius=self._lane_radius())
        except SceneError as error:
            raise SceneError(
                f"scene {self.scene.token!r}: reactive traffic follows the lanes of nuPlan map "
                f"{self.scene.map_name!r}, which a metric cache does not hold ({error})"
            ) from None

    def _lane_radius(self) -> float:
        """Far enough to hold every agent of the current frame: NAVSIM places each on its lane
        wherever it is (and removes it at the first step if beyond 100 m)."""
        scene = self.scene
        if not scene.num_agents or not scene.agent_valid[:, 0].any():
            return SCENE_MAP_RADIUS
        offsets = scene.agent_poses[scene.agent_valid[:, 0], 0, :2] - self.ego[:2]
        return max(SCENE_MAP_RADIUS, float(np.abs(offsets).max()) + 20.0)

    @cached_property
    def traffic(self) -> ReactiveTraffic:
        """NAVSIM v2.2's IDM traffic of the scene, placed once; rolled out against each plan."""
        return ReactiveTraffic(self.scene, self._agents(4.0), self.agent_lanes, self.ego[:3])

    def reactive_reference_best(self, agents: PlanAgents) -> np.ndarray:
        """Per plan, PDM-Closed's masked progress against the traffic that reacted to that plan (NAVSIM
        simulates the agents once, for the candidate, and scores PDM-Closed among them)."""
        metrics = self.pdm_closed("v2").metrics
        states, boxes, lateral = self._pdm_closed_v2_boxes
        k = len(agents)
        nc = no_at_fault_collisions(
            np.repeat(boxes, k, axis=0), np.repeat(states, k, axis=0), np.repeat(lateral, k, axis=0), agents
        )[0]
        return metrics["raw_progress"][0] * multiplier_of({**metrics, "NC": nc}, "v2")

    @cached_property
    def _pdm_closed_v2_boxes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """PDM-Closed's v2 rollout [1, 41, 11], its boxes and where a lateral contact is its fault."""
        states = self.pdm_closed("v2").states[None]
        coords = ego_boxes(states)
        area = ego_area(coords, states[..., :2], self.drivable, frozenset(self.route_lane_ids))
        return states, np.ascontiguousarray(coords[:, :, :4]), area.multiple_lanes | area.non_drivable

    @cached_property
    def human_reactive(self) -> Reference | None:
        """The logged human scored alone among traffic that reacted to it (v2's human filter)."""
        if self.human is None:
            return None
        states = self.human.states[None]
        agents = self.traffic.plan_agents(states)
        metrics = plan_metrics(states, self.context("v2", with_history=False), "v2", plan_agents=agents)
        return Reference(self.human.poses, self.human.states, metrics)


def proposal_scores(metrics: dict, version: str) -> np.ndarray:
    """PDM-Closed's own aggregation over its proposals (EP normalised within the batch)."""
    multiplier = multiplier_of(metrics, version)
    ep = ego_progress(metrics["raw_progress"], multiplier, version)
    return aggregate({**metrics, "EP": ep}, version, multiplier=multiplier)


def past_states(times_us: np.ndarray, states: np.ndarray) -> np.ndarray:
    """v2's HC padding (`_calculate_history_comfort`): the past ego states [H, 11] at `times_us`
    interpolated every 0.1 s over [first, last), the last of those samples dropped as NAVSIM drops it."""
    if len(times_us) < 2:
        return np.zeros((0, STATE_SIZE))
    values = np.array(states, dtype=np.float64)[None].copy()
    values[0, :, S.HEADING] = np.unwrap(values[0, :, S.HEADING])
    sample = np.arange(times_us[0], times_us[-1], 100000)[:-1]
    out = interpolate_linear(times_us, values, sample)[0]
    out[:, S.HEADING] = principal_value(out[:, S.HEADING])
    return out


def inputs_observation(scene: Scene, inputs: ScoringInputs, drop: np.ndarray | None = None) -> Observation:
    """A metric cache's agents as the scorer reads them: its own box polygons at every 10 Hz step,
    shapely's centroids as the boxes' centres, the first appearance deciding whether a track stopped
    (`drop` [A]: tracks left out of every step)."""
    valid = scene.agent_valid if drop is None else scene.agent_valid & ~drop[:, None]
    n = scene.num_agents
    is_agent = np.isin(scene.agent_categories, list(AGENT_CATEGORIES))
    first = np.argmax(scene.agent_valid, axis=1) if n else np.zeros(0, int)
    first_speed = np.hypot(*scene.agent_velocities[np.arange(n), first].T) if n else np.zeros(0)
    return Observation(
        np.ascontiguousarray(inputs.agent_corners),
        np.ascontiguousarray(inputs.agent_centroids),
        scene.agent_poses[..., 2].copy(),
        scene.agent_velocities,
        valid,
        is_agent,
        ~is_agent | (first_speed <= COLLISION_STOPPED_SPEED),
        scene.agent_ids,
    )
