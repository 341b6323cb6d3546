"""Map geometry for the procedural scenes: multi-lane roads split into roadblocks, and four-way
intersections with lane connectors, in nuPlan's layer semantics (lanes inside roadblocks,
connectors inside roadblock connectors inside an intersection polygon).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from navplan.data.scene import Area, Lane, MapData, Roadblock


def arc_path(start: np.ndarray, heading: float, length: float, curvature: float, step: float = 1.0) -> np.ndarray:
    """Poses [N, 3] along a constant-curvature arc (a line when curvature is 0)."""
    s = np.arange(0.0, length + 1e-9, step)
    if abs(curvature) < 1e-9:
        x = start[0] + s * np.cos(heading)
        y = start[1] + s * np.sin(heading)
        h = np.full_like(s, heading)
    else:
        h = heading + curvature * s
        x = start[0] + (np.sin(h) - np.sin(heading)) / curvature
        y = start[1] - (np.cos(h) - np.cos(heading)) / curvature
    return np.column_stack([x, y, h])


def offset(path: np.ndarray, lateral: np.ndarray | float) -> np.ndarray:
    """Points [N, 2] shifted `lateral` metres to the left of each pose."""
    return path[:, :2] + np.asarray(lateral)[..., None] * np.column_stack([-np.sin(path[:, 2]), np.cos(path[:, 2])])


def ring(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Closed polygon ring from a left and a right boundary running the same way."""
    pts = np.concatenate([right, left[::-1]], axis=0)
    return np.concatenate([pts, pts[:1]], axis=0)


@dataclass
class MapBuilder:
    lanes: list = field(default_factory=list)
    blocks: list = field(default_factory=list)
    intersections: list = field(default_factory=list)

    def add_block(self, block_id: str, polygon: np.ndarray, lane_ids: list[str], connector: bool = False) -> None:
        self.blocks.append(
            dict(id=block_id, polygon=polygon, lanes=lane_ids, incoming=[], outgoing=[], connector=connector)
        )

    def add_lane(
        self,
        lane_id: str,
        block_id: str,
        polygon: np.ndarray,
        centerline: np.ndarray,
        speed: float,
        connector: bool = False,
    ) -> None:
        self.lanes.append(
            dict(
                id=lane_id,
                roadblock_id=block_id,
                polygon=polygon,
                centerline=centerline,
                speed=speed,
                incoming=[],
                outgoing=[],
                connector=connector,
            )
        )

    def link(self, a: str, b: str) -> None:
        """Lane a -> lane b, and their roadblocks."""
        lanes = {lane["id"]: lane for lane in self.lanes}
        blocks = {block["id"]: block for block in self.blocks}
        lanes[a]["outgoing"].append(b)
        lanes[b]["incoming"].append(a)
        ba, bb = lanes[a]["roadblock_id"], lanes[b]["roadblock_id"]
        if bb not in blocks[ba]["outgoing"]:
            blocks[ba]["outgoing"].append(bb)
            blocks[bb]["incoming"].append(ba)

    def road(
        self,
        prefix: str,
        axis: np.ndarray,
        lane_width: float,
        n_forward: int,
        n_backward: int,
        block_length: float,
        speed: float,
        shoulder: float = 0.0,
        closed: tuple[int, float, float] | None = None,
        wiggle: np.ndarray | None = None,
    ) -> tuple[list[list[str]], list[list[str]]]:
        """A road along `axis` (poses at 1 m): forward lanes right of the axis, backward lanes left.

        Returns lane ids per block, [block][lane], for each direction (forward lane 0 is next to
        the axis). `closed` = (forward lane, start m, end m) removes that lane's surface from the
        roadblock polygon (a work zone); `wiggle` [N] perturbs the outer road edge.
        """
        n = len(axis)
        cuts = list(range(0, n - 1, int(block_length))) + [n - 1]
        forward_ids, backward_ids = [], []
        edge_noise = np.zeros(n) if wiggle is None else wiggle
        for b, (i0, i1) in enumerate(zip(cuts[:-1], cuts[1:], strict=False)):
            seg = axis[i0 : i1 + 1]
            fwd = []
            for lane in range(n_forward):
                lane_id = f"{prefix}F{b}_{lane}"
                left = offset(seg, -lane * lane_width)
                right = offset(seg, -(lane + 1) * lane_width)
                center = offset(seg, -(lane + 0.5) * lane_width)
                self.add_lane(lane_id, f"{prefix}F{b}", ring(left, right), center, speed)
                fwd.append(lane_id)
            outer = -(n_forward * lane_width + shoulder) - edge_noise[i0 : i1 + 1]
            polygon = shapely.Polygon(ring(offset(seg, 0.0), offset(seg, outer)))
            if closed is not None:
                lane, s0, s1 = closed
                a0, a1 = max(int(s0), i0), min(int(s1), i1)
                if a1 > a0:
                    part = axis[a0 : a1 + 1]
                    cut = shapely.Polygon(
                        ring(offset(part, -lane * lane_width + 0.01), offset(part, -(lane + 1) * lane_width))
                    )
                    polygon = polygon.difference(cut)
                    if polygon.geom_type != "Polygon":
                        polygon = max(polygon.geoms, key=lambda g: g.area)
            self.add_block(f"{prefix}F{b}", np.asarray(polygon.exterior.coords), fwd)
            forward_ids.append(fwd)
            if n_backward:
                rev = seg[::-1].copy()
                rev[:, 2] += np.pi
                bwd = []
                for lane in range(n_backward):
                    lane_id = f"{prefix}B{b}_{lane}"
                    left = offset(rev, -lane * lane_width)
                    right = offset(rev, -(lane + 1) * lane_width)
                    self.add_lane(
                        lane_id, f"{prefix}B{b}", ring(left, right), offset(rev, -(lane + 0.5) * lane_width), speed
                    )
                    bwd.append(lane_id)
                self.add_block(f"{prefix}B{b}", ring(offset(rev, 0.0), offset(rev, -n_backward * lane_width)), bwd)
                backward_ids.append(bwd)
        for b in range(len(forward_ids) - 1):
            for lane in range(n_forward):
                self.link(forward_ids[b][lane], forward_ids[b + 1][lane])
            for lane in range(n_backward):
                self.link(backward_ids[b + 1][lane], backward_ids[b][lane])
        return forward_ids, backward_ids

    def connector(
        self, lane_id: str, block_id: str, start: np.ndarray, end: np.ndarray, width: float, speed: float
    ) -> None:
        """A lane connector from pose `start` to pose `end` (quadratic Bezier through the tangents)."""
        p0, p2 = start[:2], end[:2]
        d0 = np.array([np.cos(start[2]), np.sin(start[2])])
        d2 = np.array([np.cos(end[2]), np.sin(end[2])])
        cross = d0[0] * d2[1] - d0[1] * d2[0]
        if abs(cross) < 1e-6:
            p1 = (p0 + p2) / 2
        else:
            t = ((p2 - p0)[0] * d2[1] - (p2 - p0)[1] * d2[0]) / cross
            p1 = p0 + t * d0
        length = np.linalg.norm(p2 - p0) * 1.2
        u = np.linspace(0, 1, max(int(length), 2) + 1)[:, None]
        pts = (1 - u) ** 2 * p0 + 2 * (1 - u) * u * p1 + u**2 * p2
        heading = np.arctan2(np.gradient(pts[:, 1]), np.gradient(pts[:, 0]))
        path = np.column_stack([pts, heading])
        poly = ring(offset(path, width / 2), offset(path, -width / 2))
        if not any(block["id"] == block_id for block in self.blocks):
            self.add_block(block_id, poly, [], connector=True)
        block = next(block for block in self.blocks if block["id"] == block_id)
        block["lanes"].append(lane_id)
        merged = shapely.union(shapely.Polygon(block["polygon"]), shapely.Polygon(poly))
        if merged.geom_type == "Polygon":
            block["polygon"] = np.asarray(merged.exterior.coords)
        self.add_lane(lane_id, block_id, poly, pts, speed, connector=True)

    def build(self) -> MapData:
        lanes = tuple(
            Lane(
                lane["id"],
                lane["roadblock_id"],
                np.asarray(lane["polygon"]),
                np.asarray(lane["centerline"]),
                float(lane["speed"]),
                tuple(lane["incoming"]),
                tuple(lane["outgoing"]),
                lane["connector"],
            )
            for lane in self.lanes
        )
        blocks = tuple(
            Roadblock(
                b["id"],
                np.asarray(b["polygon"]),
                tuple(b["lanes"]),
                tuple(b["incoming"]),
                tuple(b["outgoing"]),
                b["connector"],
            )
            for b in self.blocks
        )
        areas = tuple(Area(f"I{i}", np.asarray(p)) for i, p in enumerate(self.intersections))
        return MapData(lanes, blocks, areas, ())
