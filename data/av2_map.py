"""An Argoverse 2 vector map (`log_map_archive_*.json`) as the nuPlan-style `MapData` the scorer reads.

Rules (those of `tests/fixtures/vectors/av2/README.md`, so converted windows equal the reference scenes):
each VEHICLE lane segment is one lane in its own roadblock (`L<id>` in `RB<id>`); an intersection
segment is a lane connector in its own roadblock connector (`C<id>` in `RC<id>`); BIKE and BUS
segments and links to them are left out. The lane polygon is the left boundary followed by the
reversed right boundary (repaired if invalid); the centreline averages both boundaries resampled to
the same count, ceil(mean boundary length / 1 m) + 1 points (or the map's own `centerline` where
it has one). Intersections are the lane-connector polygons, each grown by 5 cm, merged per
connected cluster, holes filled; AV2's drivable areas become
carpark areas so the drivable area is the real paved surface. AV2 has no speed limits: 25 mph.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from navplan.data.scene import Area, Lane, MapData, Roadblock, SceneError, without_repeated_points

SPEED_LIMIT_MPS = 11.176  # 25 mph: AV2 maps carry no speed limits
CENTERLINE_SPACING_M = 1.0
INTERSECTION_MARGIN_M = 0.05  # each connector grown by 5 cm, so that touching connectors merge


class Av2MapError(SceneError):
    """An AV2 map file is missing or malformed; the message names the file and the key."""


@dataclass(frozen=True)
class Av2Map:
    data: MapData
    lane_ids: dict[int, str]  # AV2 segment id -> lane id
    neighbours: dict[str, tuple[str, ...]]  # lane id -> left / right neighbour lane ids


def load_av2_map(path: str | Path) -> Av2Map:
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as handle:
            raw = json.load(handle)
    except FileNotFoundError:
        raise Av2MapError(f"{path}: no such map file") from None
    except json.JSONDecodeError as error:
        raise Av2MapError(f"{path}: not valid JSON ({error})") from None
    try:
        return build_av2_map(raw)
    except (KeyError, TypeError, ValueError) as error:
        raise Av2MapError(f"{path}: malformed map ({type(error).__name__}: {error})") from None


def _xy(points: list) -> np.ndarray:
    return np.array([[p["x"], p["y"]] for p in points], dtype=np.float64)


def _resample(line: np.ndarray, count: int) -> np.ndarray:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    target = np.linspace(0.0, arc[-1], count)
    return np.column_stack([np.interp(target, arc, line[:, 0]), np.interp(target, arc, line[:, 1])])


def _length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())


def lane_centerline(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    count = int(np.ceil((_length(left) + _length(right)) / 2.0 / CENTERLINE_SPACING_M)) + 1
    return (_resample(left, max(count, 2)) + _resample(right, max(count, 2))) / 2.0


def _ring(polygon: shapely.Polygon) -> np.ndarray:
    return np.asarray(polygon.exterior.coords, dtype=np.float64)


def _lane_polygon(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    ring = np.concatenate([left, right[::-1], left[:1]])
    polygon = shapely.Polygon(ring)
    if polygon.is_valid:
        return ring
    repaired = shapely.make_valid(polygon)
    parts = [g for g in getattr(repaired, "geoms", [repaired]) if isinstance(g, shapely.Polygon)]
    return _ring(max(parts, key=lambda g: g.area)) if parts else ring


def build_av2_map(raw: dict) -> Av2Map:
    segments = {int(k): v for k, v in raw["lane_segments"].items() if v["lane_type"] == "VEHICLE"}
    ids = {sid: (f"C{sid}" if seg["is_intersection"] else f"L{sid}") for sid, seg in segments.items()}
    lanes, blocks, neighbours = [], [], {}
    for sid in sorted(segments):
        seg = segments[sid]
        left, right = _xy(seg["left_lane_boundary"]), _xy(seg["right_lane_boundary"])
        connector = bool(seg["is_intersection"])
        lane_id = ids[sid]
        block_id = ("RC" if connector else "RB") + str(sid)
        centerline = without_repeated_points(
            _xy(seg["centerline"]) if seg.get("centerline") else lane_centerline(left, right)
        )
        ring = _lane_polygon(left, right)
        outgoing = tuple(ids[s] for s in seg.get("successors") or [] if s in ids)
        incoming = tuple(ids[s] for s in seg.get("predecessors") or [] if s in ids)
        lanes.append(Lane(lane_id, block_id, ring, centerline, SPEED_LIMIT_MPS, incoming, outgoing, connector))
        blocks.append(
            Roadblock(
                block_id,
                ring,
                (lane_id,),
                tuple(
                    ("RC" if segments[s]["is_intersection"] else "RB") + str(s)
                    for s in seg.get("predecessors") or []
                    if s in ids
                ),
                tuple(
                    ("RC" if segments[s]["is_intersection"] else "RB") + str(s)
                    for s in seg.get("successors") or []
                    if s in ids
                ),
                connector,
            )
        )
        neighbours[lane_id] = tuple(
            ids[n] for n in (seg.get("left_neighbor_id"), seg.get("right_neighbor_id")) if n in ids
        )
    connectors = [shapely.Polygon(lane.polygon) for lane in lanes if lane.connector]
    intersections = ()
    if connectors:
        merged = shapely.unary_union([p.buffer(INTERSECTION_MARGIN_M) for p in connectors])
        parts = [g for g in getattr(merged, "geoms", [merged]) if isinstance(g, shapely.Polygon)]
        intersections = tuple(Area(f"I{i}", _ring(shapely.Polygon(part.exterior))) for i, part in enumerate(parts))
    carparks = tuple(
        Area(f"DA{key}", np.concatenate([_xy(area["area_boundary"]), _xy(area["area_boundary"][:1])]))
        for key, area in raw.get("drivable_areas", {}).items()
    )
    return Av2Map(
        MapData(tuple(lanes), tuple(blocks), intersections, carparks), {sid: ids[sid] for sid in ids}, neighbours
    )
