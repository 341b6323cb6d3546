"""The scorer's agents when traffic reacts (NAVSIM v2.2 `NavsimIDMTrafficAgents`): one observation
per simulated ego, the log's everywhere but for the vehicles seen at t = 0.

Step 0 is the log's current frame, whole (NAVSIM hands the scorer `current_tracked_objects`, with
no box dropped for touching the ego). From step 1 every such vehicle is either an IDM vehicle
(its box on its lane), a parked one kept at its t = 0 box while no IDM vehicle overlaps it, or
gone; vehicles that enter the log later never appear. Pedestrians, bicycles and static objects
replay their logs. The scorer still classifies a contact with the object as it was at t = 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from navplan.data.geometry import box_corners
from navplan.data.scene import MapData, Scene
from navplan.scoring.box_intersection import CULL_CHUNK, box_circles, window_boxes
from navplan.scoring.observation import Observation
from navplan.scoring.traffic.parameters import NAVSIM_IDM, IdmParameters
from navplan.scoring.traffic.placement import IdmScene, current_agents, place_vehicles
from navplan.scoring.traffic.rollout import roll_out_traffic


class ReactiveTraffic:
    """One scene's IDM traffic: placed once, rolled out against any batch of simulated egos."""

    def __init__(
        self,
        scene: Scene,
        replay: Observation,
        lane_map: MapData,
        ego: np.ndarray,
        parameters: IdmParameters = NAVSIM_IDM,
    ):
        """`replay`: the log's agents at the 41 scoring steps, none dropped; `ego`: the rear-axle
        pose [3] now."""
        self.scene = scene
        self.replay = replay
        self.parameters = parameters
        # a parked vehicle stays as the log holds it (a metric cache's own polygon)
        self.vehicles: IdmScene = place_vehicles(scene, lane_map, ego, replay.corners[:, 0], parameters)

    def plan_agents(self, ego_states: np.ndarray) -> PlanAgents:
        """The scorer's agents for each simulated ego [K, 41, 11]."""
        poses, _, alive, parked = roll_out_traffic(self.vehicles, ego_states, self.parameters)
        base, v = self.replay, self.vehicles
        k = len(ego_states)
        corners = np.repeat(base.corners[None], k, axis=0)
        centers = np.repeat(base.centers[None], k, axis=0)
        valid = np.repeat(base.valid[None], k, axis=0)
        valid[:, :, 0] = current_agents(self.scene)
        valid[:, v.vehicle_rows, 1:] = False
        if len(v):
            boxes = box_corners(
                poses[..., 0],
                poses[..., 1],
                np.cos(poses[..., 2]),
                np.sin(poses[..., 2]),
                v.half_length[None, :, None],
                v.half_width[None, :, None],
            )
            corners[:, v.rows, 1:] = boxes[:, :, 1:, :4]
            centers[:, v.rows, 1:] = poses[:, :, 1:, :2]
            valid[:, v.rows, 1:] = alive[:, :, 1:]
        if len(v.parked_rows):
            corners[:, v.parked_rows, 1:] = v.parked_boxes[None, :, None]
            centers[:, v.parked_rows, 1:] = base.centers[v.parked_rows, :1][None]
            valid[:, v.parked_rows, 1:] = parked[:, :, 1:]
        return PlanAgents(corners, centers, valid, base.is_agent, base.is_stopped, base.track_ids)


@dataclass(frozen=True)
class PlanAgents:
    """Each plan's own agents at the scoring steps ([K, A, S, ...]), read by NC and TTC as they read
    an `Observation`; kind and stopped-ness are the t = 0 objects', shared."""

    corners: np.ndarray  # [K, A, S, 4, 2]
    centers: np.ndarray  # [K, A, S, 2]
    valid: np.ndarray  # [K, A, S]
    is_agent: np.ndarray  # [A]
    is_stopped: np.ndarray  # [A]
    track_ids: tuple[str, ...]

    def __len__(self) -> int:
        return self.valid.shape[0]

    @property
    def steps(self) -> int:
        return self.valid.shape[2]

    def grouped(self, reach: int) -> tuple[np.ndarray, ...]:
        """(corners, circles, centers, valid, windows), plan axis first (`Observation.grouped`)."""
        k, a, s = self.valid.shape
        windows = window_boxes(self.corners.reshape(k * a, s, 4, 2), self.valid.reshape(k * a, s), CULL_CHUNK, reach)
        return (
            self.corners,
            self.circles,
            self.centers,
            self.valid,
            windows.reshape(k, a, (s + CULL_CHUNK - 1) // CULL_CHUNK, 4),
        )

    @cached_property
    def circles(self) -> np.ndarray:
        return box_circles(self.corners)
