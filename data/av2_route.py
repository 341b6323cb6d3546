"""The route of an AV2 window: the logged ego path map-matched to lanes, then extended ahead.

A Viterbi search over candidate lanes per 0.1 s sample of the ego path (lanes whose polygon lies
within 1.5 m and whose direction is within 60 degrees), with emission cost = distance to the
centreline + 3 x heading error (rad) + 5 x distance outside the polygon, and transition costs
0 (same lane), 0.5 (successor), 2 (successor of a successor), 3 (left / right neighbour), 50
(anything else). The matched lanes are extended along the straightest successors for >= 60 m.
"""

from __future__ import annotations

import numpy as np
import shapely

from navplan.data.av2_map import Av2Map
from navplan.data.geometry import wrap_angle

NEAR_M = 1.5
MAX_HEADING_ERROR = np.deg2rad(60.0)
HEADING_WEIGHT, OUTSIDE_WEIGHT = 3.0, 5.0
COST_STAY, COST_SUCCESSOR, COST_SKIP, COST_NEIGHBOUR, COST_OTHER = 0.0, 0.5, 2.0, 3.0, 50.0
EXTENSION_M = 60.0


def _heading_at(centerline: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(distance, heading) of the nearest centreline segment to a point."""
    a, b = centerline[:-1], centerline[1:]
    d = b - a
    length2 = np.maximum((d**2).sum(axis=1), 1e-12)
    t = np.clip(((point - a) * d).sum(axis=1) / length2, 0.0, 1.0)
    nearest = a + t[:, None] * d
    distance = np.hypot(*(nearest - point).T)
    i = int(np.argmin(distance))
    return float(distance[i]), float(np.arctan2(d[i, 1], d[i, 0]))


def match_route(poses: np.ndarray, av2_map: Av2Map) -> list[str]:
    """Lane ids along the path poses [N, 3] (x, y, heading), extended ahead; [] if nothing matches."""
    lanes = [lane for lane in av2_map.data.lanes]
    if not lanes or len(poses) == 0:
        return []
    polygons = np.array([shapely.Polygon(lane.polygon) for lane in lanes], dtype=object)
    points = shapely.points(poses[:, :2])
    outside = shapely.distance(polygons[:, None], points[None, :])  # [L, N], 0 inside
    steps: list[tuple[list[int], np.ndarray]] = []
    for n in range(len(poses)):
        candidates, costs = [], []
        for li in np.flatnonzero(outside[:, n] <= NEAR_M):
            distance, heading = _heading_at(lanes[li].centerline, poses[n, :2])
            error = abs(float(wrap_angle(np.array(poses[n, 2] - heading))))
            if error <= MAX_HEADING_ERROR:
                candidates.append(int(li))
                costs.append(distance + HEADING_WEIGHT * error + OUTSIDE_WEIGHT * outside[li, n])
        if candidates:
            steps.append((candidates, np.array(costs)))
    if not steps:
        return []
    index = {lane.id: i for i, lane in enumerate(lanes)}
    successors = [{index[s] for s in lane.outgoing if s in index} for lane in lanes]
    neighbours = [{index[s] for s in av2_map.neighbours.get(lane.id, ()) if s in index} for lane in lanes]

    def transition(a: int, b: int) -> float:
        if a == b:
            return COST_STAY
        if b in successors[a]:
            return COST_SUCCESSOR
        if any(b in successors[s] for s in successors[a]):
            return COST_SKIP
        if b in neighbours[a]:
            return COST_NEIGHBOUR
        return COST_OTHER

    total = steps[0][1].copy()
    back: list[np.ndarray] = []
    for (prev, _), (cand, cost) in zip(steps[:-1], steps[1:], strict=False):
        matrix = np.array([[total[i] + transition(a, b) for i, a in enumerate(prev)] for b in cand])  # [new, old]
        back.append(np.argmin(matrix, axis=1))
        total = matrix.min(axis=1) + cost
    path = [int(np.argmin(total))]
    for pointers in reversed(back):
        path.append(int(pointers[path[-1]]))
    path.reverse()
    sequence: list[int] = []
    for (cand, _), choice in zip(steps, path, strict=False):
        lane = cand[choice]
        if not sequence or sequence[-1] != lane:
            sequence.append(lane)
    return [lanes[i].id for i in _extend(sequence, lanes, successors)]


def _direction(line: np.ndarray, end: bool) -> float:
    a, b = (line[-2], line[-1]) if end else (line[0], line[1])
    return float(np.arctan2(b[1] - a[1], b[0] - a[0]))


def _extend(sequence: list[int], lanes, successors) -> list[int]:
    """Follow the straightest successor from the last matched lane until >= 60 m are added."""
    added, current = 0.0, sequence[-1]
    seen = set(sequence)
    while added < EXTENSION_M and successors[current]:
        heading = _direction(lanes[current].centerline, end=True)
        options = [s for s in sorted(successors[current]) if s not in seen]
        if not options:
            break
        current = min(
            options,
            key=lambda s: abs(float(wrap_angle(np.array(_direction(lanes[s].centerline, end=False) - heading)))),
        )
        sequence.append(current)
        seen.add(current)
        added += float(np.linalg.norm(np.diff(lanes[current].centerline, axis=0), axis=1).sum())
    return sequence
