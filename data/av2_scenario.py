"""Argoverse 2 motion-forecasting scenarios (`scenario_<id>.parquet` + `log_map_archive_<id>.json`)
as `Scene`s: 110 steps at 10 Hz, every 5th a 2 Hz frame, windows of 4 history + 10 future frames.

The parquet gives centres, headings and velocities in the city frame but no box sizes, so sizes
come per type from `TYPE_SIZES` (typical dimensions, documented here, not measured). The AV's own
track (`track_id == "AV"`) is the ego; its position is taken as the rear axle (the AV2 ego frame's
origin); its acceleration is the central difference of its velocity over +-0.5 s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as parquet

from navplan.data.av2 import (
    FUTURE_FRAMES,
    HISTORY_FRAMES,
    ROUTE_AHEAD_S,
    ROUTE_BEHIND_S,
    Av2Error,
)
from navplan.data.av2_map import load_av2_map
from navplan.data.av2_route import match_route
from navplan.data.constants import CATEGORIES
from navplan.data.geometry import absolute_to_relative
from navplan.data.scene import Scene

STEP_S = 0.1
FRAME_STRIDE = 5
# object_type -> (NAVSIM category, length, width, height in metres)
TYPE_SIZES = {
    "vehicle": ("vehicle", 4.6, 1.9, 1.6),
    "bus": ("vehicle", 12.0, 2.6, 3.2),
    "pedestrian": ("pedestrian", 0.6, 0.6, 1.7),
    "cyclist": ("bicycle", 1.8, 0.7, 1.7),
    "motorcyclist": ("bicycle", 2.0, 0.8, 1.6),
    "riderless_bicycle": ("bicycle", 1.8, 0.6, 1.1),
    "construction": ("traffic_cone", 0.5, 0.5, 1.0),
    "static": ("generic_object", 1.0, 1.0, 1.0),
    "background": ("generic_object", 1.0, 1.0, 1.0),
    "unknown": ("generic_object", 1.0, 1.0, 1.0),
}
STATIC_TYPES = {"construction", "static", "background", "unknown"}


def load_scenario(path: str | Path, frame_interval: int | None = 1) -> list[Scene]:
    path = Path(path)
    try:
        table = parquet.read_table(path)
    except FileNotFoundError:
        raise Av2Error(f"{path}: no such scenario file") from None
    except Exception as error:
        raise Av2Error(f"{path}: not a readable parquet scenario ({error})") from None
    needed = {"track_id", "object_type", "timestep", "position_x", "position_y", "heading", "velocity_x", "velocity_y"}
    missing = needed - set(table.column_names)
    if missing:
        raise Av2Error(f"{path}: missing columns {sorted(missing)}")
    scenario_id = path.stem.removeprefix("scenario_")
    maps = sorted(path.parent.glob("log_map_archive_*.json"))
    if not maps:
        raise Av2Error(f"{path.parent}: no log_map_archive_*.json beside the scenario")
    av2_map = load_av2_map(maps[0])
    columns = {name: np.asarray(table[name].to_numpy(zero_copy_only=False)) for name in needed}
    steps = int(columns["timestep"].max()) + 1
    tracks = sorted(set(columns["track_id"].tolist()))
    if "AV" not in tracks:
        raise Av2Error(f"{path}: no AV track")
    state = np.full((len(tracks), steps, 5), np.nan)  # x, y, heading, vx, vy
    index = {t: i for i, t in enumerate(tracks)}
    rows = np.array([index[t] for t in columns["track_id"]])
    state[rows, columns["timestep"].astype(int)] = np.column_stack(
        [columns[k] for k in ("position_x", "position_y", "heading", "velocity_x", "velocity_y")]
    )
    kinds = {}
    for track, kind in zip(columns["track_id"], columns["object_type"], strict=False):
        kinds.setdefault(track, str(kind))
    ego_i = index["AV"]
    others = [i for i, t in enumerate(tracks) if t != "AV"]
    frame_steps = np.arange(0, steps, FRAME_STRIDE)
    length = HISTORY_FRAMES + FUTURE_FRAMES
    step = length if frame_interval is None else frame_interval
    scenes = []
    for start in range(0, len(frame_steps) - length + 1, step):
        j = start + HISTORY_FRAMES - 1
        window = frame_steps[start : start + length]
        scenes.append(_scene(scenario_id, j, window, state, ego_i, others, tracks, kinds, av2_map, maps[0].stem))
    return scenes


def _ego_state(state: np.ndarray, ego_i: int, step: int) -> np.ndarray:
    x, y, h, vx, vy = state[ego_i, step]
    lo, hi = max(step - 5, 0), min(step + 5, state.shape[1] - 1)
    accel = (state[ego_i, hi, 3:5] - state[ego_i, lo, 3:5]) / ((hi - lo) * STEP_S)
    c, s = np.cos(h), np.sin(h)
    return np.array(
        [x, y, h, c * vx + s * vy, -s * vx + c * vy, c * accel[0] + s * accel[1], -s * accel[0] + c * accel[1]]
    )


def _scene(scenario_id, j, window, state, ego_i, others, tracks, kinds, av2_map, map_name) -> Scene:
    history, future = window[:HISTORY_FRAMES], window[HISTORY_FRAMES:]
    ego_states = np.stack([_ego_state(state, ego_i, s) for s in history])
    human = absolute_to_relative(ego_states[-1, :3], state[ego_i, future, :3])
    keys = window[HISTORY_FRAMES - 1 :]
    block = state[others][:, keys]  # [A, 11, 5]
    valid = ~np.isnan(block[..., 0])
    present = valid.any(axis=1)
    block, valid = block[present], valid[present]
    ids = [tracks[i] for i, p in zip(others, present, strict=False) if p]
    info = [TYPE_SIZES.get(kinds[t], TYPE_SIZES["unknown"]) for t in ids]
    velocities = np.nan_to_num(block[..., 3:5])
    velocities[[kinds[t] in STATIC_TYPES for t in ids]] = 0.0
    now = window[HISTORY_FRAMES - 1]
    lo, hi = max(int(now - ROUTE_BEHIND_S / STEP_S), 0), min(int(now + ROUTE_AHEAD_S / STEP_S), state.shape[1] - 1)
    path = state[ego_i, lo : hi + 1, :3]
    lanes = match_route(path[~np.isnan(path[:, 0])], av2_map)
    blocks = {lane.id: lane.roadblock_id for lane in av2_map.data.lanes}
    token = f"av2mf_{scenario_id[:8]}_j{j:02d}"
    return Scene(
        token=token,
        log_name=scenario_id,
        map_name=map_name,
        source="av2",
        timestamp_us=int(now) * 100_000,
        ego_times=np.arange(-HISTORY_FRAMES + 1, 1) * 0.5,
        ego_states=ego_states,
        agent_ids=tuple(ids),
        agent_categories=np.array([CATEGORIES.index(i[0]) for i in info], np.int64).reshape(-1),
        agent_sizes=np.array([i[1:] for i in info], float).reshape(-1, 3),
        agent_times=np.arange(len(keys)) * 0.5,
        agent_poses=np.nan_to_num(block[..., :3]),
        agent_velocities=velocities,
        agent_valid=valid,
        map=av2_map.data,
        route_roadblock_ids=tuple(dict.fromkeys(blocks[lane] for lane in lanes)),
        human_future=human,
        previous_ego=ego_states[-2].copy(),
        previous_token=f"av2mf_{scenario_id[:8]}_j{j - 1:02d}",
        driving_command=3,
        tags=("real", "argoverse2", "motion_forecasting"),
    ).validate()
