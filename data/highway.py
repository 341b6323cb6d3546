"""Scenes made with highway-env: its straight multi-lane road and its IDM/MOBIL traffic, rolled
forward to give the logged futures, with an IDM/MOBIL-driven ego whose future is the human plan.

highway-env is the proxy the field runs CI on; turning its frames into `Scene`s lets every policy,
trainer and the exact PDM scorer run on it unchanged. Which scenes are shipped, made or cached on disk
is `navplan.sources.highway`.
"""

from __future__ import annotations

import numpy as np

from navplan.data.constants import REAR_AXLE_TO_CENTER
from navplan.data.geometry import absolute_to_relative
from navplan.data.scene import Lane, MapData, Roadblock, Scene

DT = 0.1
WARMUP_STEPS = 20  # 2 s of traffic before the first history frame
HISTORY_STEPS = 15  # ego history 1.5 s (4 frames at 2 Hz incl. now)
FUTURE_STEPS = 50  # agents and the human 5 s ahead
BLOCK_LENGTH = 50.0  # m per roadblock of the cropped map
MAP_BEHIND, MAP_AHEAD = 100.0, 300.0
VEHICLE_SIZE = (5.0, 2.0, 1.5)  # highway-env's Vehicle.LENGTH, WIDTH; a height for the box
GENERATOR_VERSION = 1
"""Bumped when a change here changes a scene: disk caches and the shipped set carry it."""


def make_highway_env(lanes: int, vehicles: int):
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers highway-env's envs)

    return gym.make("highway-fast-v0", config={"lanes_count": lanes, "vehicles_count": vehicles}).unwrapped


def generate_highway_scene(seed: int, lanes: int = 3, vehicles: int = 20, env=None) -> Scene:
    """Scene of highway-env episode `seed`: same arguments, same scene (`env` reuses a made env)."""
    from highway_env.vehicle.behavior import IDMVehicle

    env = env or make_highway_env(lanes, vehicles)
    env.reset(seed=seed)
    road = env.unwrapped.road
    controlled = env.unwrapped.vehicle
    rng = np.random.default_rng(seed)
    ego = IDMVehicle.create_from(controlled)
    ego.target_speed = float(rng.uniform(22.0, 30.0))
    road.vehicles[road.vehicles.index(controlled)] = ego
    road.np_random = np.random.default_rng(seed)  # MOBIL's politeness draws, reproducibly
    others = [v for v in road.vehicles if v is not ego]
    track = []  # [steps, 1 + V, 4]: x, y, heading, speed of ego then others (centres)
    for step in range(WARMUP_STEPS + HISTORY_STEPS + FUTURE_STEPS + 1):
        if step >= WARMUP_STEPS:
            track.append([[v.position[0], v.position[1], v.heading, v.speed] for v in [ego] + others])
        road.act()
        road.step(DT)
    return _scene_from_track(np.array(track), seed, lanes)


def _scene_from_track(track: np.ndarray, seed: int, lanes: int) -> Scene:
    now = HISTORY_STEPS
    ego_centre = track[:, 0]
    heading = ego_centre[:, 2]
    rear = ego_centre[:, :2] - REAR_AXLE_TO_CENTER * np.column_stack([np.cos(heading), np.sin(heading)])
    speed = ego_centre[:, 3]
    accel = np.gradient(speed, DT)
    yaw_rate = np.gradient(np.unwrap(heading), DT)
    ego_full = np.column_stack([rear, heading, speed, np.zeros_like(speed), accel, speed * yaw_rate])
    history = ego_full[now - HISTORY_STEPS : now + 1 : 5]
    ego_pose = ego_full[now, :3]
    future = np.column_stack([rear, heading])[now + 5 : now + FUTURE_STEPS + 1 : 5]
    human = absolute_to_relative(ego_pose, future)

    keyframes = track[now : now + FUTURE_STEPS + 1 : 5, 1:]  # [11, V, 4]
    x0 = float(np.floor((ego_pose[0] - MAP_BEHIND) / BLOCK_LENGTH) * BLOCK_LENGTH)
    x1 = x0 + MAP_BEHIND + MAP_AHEAD
    inside = (keyframes[0, :, 0] >= x0) & (keyframes[0, :, 0] <= x1)
    agents = keyframes[:, inside].transpose(1, 0, 2)  # [A, 11, 4]
    velocities = agents[..., 3:4] * np.stack([np.cos(agents[..., 2]), np.sin(agents[..., 2])], axis=-1)
    return highway_scene(
        seed, lanes, x0, history, human, np.flatnonzero(inside), np.ascontiguousarray(agents[..., :3]), velocities
    )


def highway_scene(
    seed: int,
    lanes: int,
    x0: float,
    ego_states: np.ndarray,
    human_future: np.ndarray,
    vehicles: np.ndarray,
    agent_poses: np.ndarray,
    agent_velocities: np.ndarray,
) -> Scene:
    """The scene of episode `seed` from what varies between episodes: the map's start x0, the ego's
    4 history states, the human future and the vehicles (highway-env indices) with their keyframes;
    the map, times, ids and sizes follow from those (what the shipped set stores)."""
    x1 = x0 + MAP_BEHIND + MAP_AHEAD
    count = len(vehicles)
    return Scene(
        token=f"highway-{seed:06d}",
        log_name=f"highway-env-l{lanes}",
        map_name=f"highway-straight-{lanes}",
        source="highway",
        timestamp_us=1_000_000_000 + seed * 10_000_000,
        ego_times=np.array([-1.5, -1.0, -0.5, 0.0]),
        ego_states=ego_states,
        agent_ids=tuple(f"vehicle-{i}" for i in vehicles),
        agent_categories=np.zeros(count, np.int64),
        agent_sizes=np.tile(VEHICLE_SIZE, (count, 1)),
        agent_times=np.arange(11) * 0.5,
        agent_poses=np.ascontiguousarray(agent_poses),
        agent_velocities=np.ascontiguousarray(agent_velocities),
        agent_valid=np.ones((count, 11), bool),
        map=_straight_map(x0, x1, lanes),
        route_roadblock_ids=tuple(f"block-{k}" for k in range(int(round((x1 - x0) / BLOCK_LENGTH)))),
        human_future=human_future,
        previous_ego=ego_states[-2].copy(),
        driving_command=1,
        tags=("highway",),
    ).validate()


def _straight_map(x0: float, x1: float, lanes: int, width: float = 4.0) -> MapData:
    """highway-env's lanes (centres at y = 4 i) cut into 50 m roadblocks, chained in x."""
    blocks, lane_list = [], []
    n_blocks = int(round((x1 - x0) / BLOCK_LENGTH))
    for k in range(n_blocks):
        a, b = x0 + k * BLOCK_LENGTH, x0 + (k + 1) * BLOCK_LENGTH
        ids = []
        for i in range(lanes):
            y = i * width
            lane_id = f"block-{k}-lane-{i}"
            ids.append(lane_id)
            lane_list.append(
                Lane(
                    lane_id,
                    f"block-{k}",
                    _rectangle(a, b, y - width / 2, y + width / 2),
                    np.array([[a + t, y] for t in np.linspace(0.0, BLOCK_LENGTH, 11)]),
                    30.0,
                    (f"block-{k - 1}-lane-{i}",) if k > 0 else (),
                    (f"block-{k + 1}-lane-{i}",) if k + 1 < n_blocks else (),
                    False,
                )
            )
        blocks.append(
            Roadblock(
                f"block-{k}",
                _rectangle(a, b, -width / 2, (lanes - 0.5) * width),
                tuple(ids),
                (f"block-{k - 1}",) if k > 0 else (),
                (f"block-{k + 1}",) if k + 1 < n_blocks else (),
                False,
            )
        )
    return MapData(tuple(lane_list), tuple(blocks))


def _rectangle(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
