"""PDM-Closed (Dauner et al., 2023) as NAVSIM's metric cache runs it: 3 paths (the centreline and
+-1 m) x 5 IDM speed fractions, each unrolled for 4 s against a constant-velocity forecast,
tracked with the LQR, scored with the PDM scorer; the best is extended to 5 s with IDM.
The result is EP's normaliser and a strong rule-based baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from navplan.data.constants import (
    EGO_HALF_LENGTH,
    EGO_WIDTH,
    PDM_FALLBACK_SPEED,
    PDM_LATERAL_OFFSETS,
    PDM_LEADING_AGENT_UPDATE,
    PDM_SPEED_FRACTIONS,
    PDM_TRAJECTORY_POSES,
    SIM_DT,
    SIM_STEPS,
)
from navplan.data.geometry import ego_corners, wrap_angle
from navplan.scoring.pdm_observation import PlannerObservation
from navplan.scoring.planning.idm import idm_step
from navplan.scoring.route import Centerline, parallel_states


@dataclass(frozen=True)
class ProposalSet:
    paths: tuple[Centerline, ...]
    lateral: np.ndarray  # [P] path index
    target_velocity: np.ndarray  # [P]


def make_proposals(centerline: Centerline, speed_limit: float | None) -> ProposalSet:
    paths = [centerline] + [Centerline.from_states(parallel_states(centerline.states, o)) for o in PDM_LATERAL_OFFSETS]
    limit = PDM_FALLBACK_SPEED if speed_limit is None else speed_limit
    targets = np.array(PDM_SPEED_FRACTIONS) * limit
    lateral = np.repeat(np.arange(len(paths)), len(targets))
    return ProposalSet(tuple(paths), lateral, np.tile(targets, len(paths)))


class ProposalUnroller:
    """`PDMGenerator`: IDM along each path with the leading object from a driving corridor."""

    def __init__(
        self,
        proposals: ProposalSet,
        observation: PlannerObservation,
        ego: np.ndarray,
        total_steps: int = PDM_TRAJECTORY_POSES,
    ):
        self.proposals = proposals
        self.obs = observation
        n = len(proposals.lateral)
        self.progress = np.zeros((n, total_steps + 1))
        self.velocity = np.zeros((n, total_steps + 1))
        self.lead = np.zeros((n, total_steps + 1, 3))  # progress, velocity, rear length
        self.poses = np.zeros((n, total_steps + 1, 3))
        self._corridors: dict[int, shapely.Geometry] = {}
        self._ego = ego
        point = shapely.Point(ego[0], ego[1])
        for lat, path in enumerate(proposals.paths):
            rows = proposals.lateral == lat
            progress = path.linestring.project(point)
            self.progress[rows, 0] = progress
            self.velocity[rows, 0] = ego[3]
            self.poses[rows, 0] = path.interpolate(np.array([progress]))[0]

    def unroll(self, rows: np.ndarray, first: int, last: int) -> None:
        for t in range(first, last + 1):
            self._update_leading(rows, t)
            nxt = idm_step(
                self.progress[rows, t - 1],
                self.velocity[rows, t - 1],
                self.lead[rows, t, 0],
                self.lead[rows, t, 1],
                self.lead[rows, t, 2],
                self.proposals.target_velocity[rows],
                SIM_DT,
            )
            self.progress[rows, t], self.velocity[rows, t] = nxt
            path = self.proposals.paths[self.proposals.lateral[rows[0]]]
            self.poses[rows, t] = path.interpolate(self.progress[rows, t])

    def _corridor(self, row: int) -> shapely.Geometry:
        lat = int(self.proposals.lateral[row])
        if lat not in self._corridors:
            path = self.proposals.paths[lat]
            start = self.progress[row, 0]
            end = start + abs(self.proposals.target_velocity.max()) * PDM_TRAJECTORY_POSES * SIM_DT
            self._corridors[lat] = path.substring(start, end).buffer(EGO_WIDTH / 2, cap_style="square")
        return self._corridors[lat]

    def _objects_at(self, t: int, corridor) -> list[tuple[str, shapely.Geometry, float, bool]]:
        """(token, polygon, projected velocity heading info) of objects meeting the corridor."""
        objects = self.obs.objects
        out = []
        live = np.flatnonzero(objects.valid[:, t])
        if len(live):
            polygons = shapely.polygons(objects.corners[live, t])
            hits = live[shapely.intersects(polygons, corridor)]
            for i in hits:
                out.append((objects.track_ids[i], shapely.Polygon(objects.corners[i, t]), int(i), False))
        for token, shape in self.obs.red_lights:
            if shape.intersects(corridor):
                out.append((token, shape, -1, True))
        return out

    def _update_leading(self, rows: np.ndarray, t: int) -> None:
        if t % PDM_LEADING_AGENT_UPDATE != 0:
            self.lead[rows, t] = self.lead[rows, t - 1]
            return
        lat = int(self.proposals.lateral[rows[0]])
        path = self.proposals.paths[lat]
        found = self._objects_at(t, self._corridor(int(rows[0])))
        progress = [float(path.linestring.project(shape.centroid)) for _, shape, _, _ in found]
        carried = np.zeros(3)  # upstream reuses one array across the proposals of a path
        for row in rows:
            ego_progress = self.progress[row, t - 1]
            ahead = [n for n, p in enumerate(progress) if p > ego_progress]
            if ahead:
                pose = self.poses[row, t - 1]
                corners = ego_corners(np.array(pose[0]), np.array(pose[1]), np.array(pose[2]))[:4]
                ego_box = shapely.Polygon(corners)
                distances = [ego_box.distance(found[n][1]) for n in ahead]
                nearest = ahead[int(np.argmin(distances))]
                carried[0] = ego_progress + min(distances)
                _, _, index, is_light = found[nearest]
                if not is_light:
                    carried[1] = self._lead_velocity(pose[2], index)
            else:
                carried[0] = path.length
                carried[2] = EGO_HALF_LENGTH
            self.lead[row, t] = carried

    def _lead_velocity(self, ego_heading: float, index: int) -> float:
        if not self.obs.objects.is_agent[index]:
            return 0.0
        relative = wrap_angle(self.obs.headings[index] - ego_heading)
        return float(self.obs.speeds[index] * np.cos(relative))


def unroll_proposals(unroller: ProposalUnroller) -> np.ndarray:
    """All proposals over the 4 s proposal horizon: poses [P, 41, 3]."""
    for lat in range(len(unroller.proposals.paths)):
        rows = np.flatnonzero(unroller.proposals.lateral == lat)
        unroller.unroll(rows, 1, SIM_STEPS)
    return unroller.poses[:, : SIM_STEPS + 1].copy()


def extend_best(unroller: ProposalUnroller, best: int) -> np.ndarray:
    """`generate_trajectory`: continue the chosen proposal to 5 s; poses [51, 3]."""
    unroller.unroll(np.array([best]), SIM_STEPS + 1, PDM_TRAJECTORY_POSES)
    return unroller.poses[best].copy()
