"""Hand-built scenes whose right answers are known by construction."""

from __future__ import annotations

import numpy as np

from navplan.data.constants import CATEGORIES
from navplan.data.scene import Area, Lane, MapData, Roadblock, Scene


def _rect(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], float)


def straight_road(agents=(), speed=10.0, intersection=None, human=None, lights=()) -> Scene:
    """Two same-direction lanes (y in [-1.75, 1.75] ego lane, [1.75, 5.25] left lane) in blocks A
    (x -60..40) and B (40..160), plus an oncoming lane (y in [5.25, 10.25], block O, off-route).

    agents: (kind, x, y, heading, vx, vy) moving at constant velocity, boxes 4.8 x 2.0 (vehicles)."""
    lanes, blocks = [], []
    for block, (x0, x1) in (("A", (-60, 40)), ("B", (40, 160))):
        ids = []
        for k, (y0, y1) in enumerate(((-1.75, 1.75), (1.75, 5.25))):
            lane_id = f"{block}{k + 1}"
            line = np.column_stack([np.arange(x0, x1 + 0.5, 1.0), np.full(int(x1 - x0) + 1, (y0 + y1) / 2)])
            nxt = (f"B{k + 1}",) if block == "A" else ()
            prv = (f"A{k + 1}",) if block == "B" else ()
            lanes.append(Lane(lane_id, block, _rect(x0, x1, y0, y1), line, 13.4, prv, nxt, False))
            ids.append(lane_id)
        blocks.append(
            Roadblock(
                block,
                _rect(x0, x1, -1.75, 5.25),
                tuple(ids),
                ("A",) if block == "B" else (),
                ("B",) if block == "A" else (),
                False,
            )
        )
    line = np.column_stack([np.arange(160, -60.5, -1.0), np.full(221, 7.75)])
    lanes.append(Lane("O1", "O", _rect(-60, 160, 5.25, 10.25), line, 13.4, (), (), False))
    blocks.append(Roadblock("O", _rect(-60, 160, 5.25, 10.25), ("O1",), (), (), False))
    areas = () if intersection is None else (Area("I", _rect(*intersection)),)
    n = len(agents)
    poses = np.zeros((n, 11, 3))
    velocities = np.zeros((n, 11, 2))
    sizes = np.zeros((n, 3))
    categories = np.zeros(n, np.int64)
    t = np.arange(11) * 0.5
    for i, (kind, x, y, h, vx, vy) in enumerate(agents):
        poses[i, :, 0], poses[i, :, 1], poses[i, :, 2] = x + vx * t, y + vy * t, h
        velocities[i] = [vx, vy]
        sizes[i] = (4.8, 2.0, 1.6) if kind == "vehicle" else (0.5, 0.5, 0.8)
        categories[i] = CATEGORIES.index(kind)
    ego = np.array([0.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0])
    history = np.array([[-speed * dt, 0.0, 0.0, speed, 0.0, 0.0, 0.0] for dt in (1.5, 1.0, 0.5)])
    return Scene(
        token="hand-made",
        log_name="hand-made",
        map_name="test",
        source="synthetic",
        timestamp_us=10_000_000,
        ego_times=np.array([-1.5, -1.0, -0.5, 0.0]),
        ego_states=np.vstack([history, ego]),
        agent_ids=tuple(f"a{i}" for i in range(n)),
        agent_categories=categories,
        agent_sizes=sizes,
        agent_times=t,
        agent_poses=poses,
        agent_velocities=velocities,
        agent_valid=np.ones((n, 11), bool),
        map=MapData(tuple(lanes), tuple(blocks), areas, ()),
        route_roadblock_ids=("A", "B"),
        human_future=human,
        previous_ego=history[2].copy(),
    ).validate()


def straight_plan(speed: float, lateral: float = 0.0, ramp: bool = True) -> np.ndarray:
    t = (np.arange(8) + 1) * 0.5
    y = lateral * np.clip(t / 2.0, 0, 1) if ramp else np.full(8, lateral)
    return np.column_stack([speed * t, y, np.zeros(8)])
