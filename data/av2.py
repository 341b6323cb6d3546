"""Argoverse 2 logs as `Scene`s: sensor-dataset logs (annotations + ego poses + vector map) and
motion-forecasting scenarios (parquet tracks + map with centrelines).

Sensor logs follow the rules of `tests/fixtures/vectors/av2/README.md`, so a converted window equals the
reference scene of the same log and frame: every 5th annotation timestamp is a 2 Hz frame; a window
is 4 history + 10 future frames on NAVSIM's nominal 0.5 s grid; the ego is the logged rear-axle pose
with velocity (acceleration) from a quadratic fit over +-0.15 s (+-0.5 s) of the ~200 Hz poses, in
the body frame; boxes go from their own timestamp's ego frame to the city frame; agent velocity is
the least-squares slope of the centre over +-0.25 s of labels (0 for static types); `EGO_VEHICLE`
rows are dropped; the route is map-matched (`data.av2_route`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.feather as feather

from navplan.data.av2_map import Av2Map, load_av2_map
from navplan.data.av2_route import match_route
from navplan.data.constants import CATEGORIES
from navplan.data.geometry import absolute_to_relative
from navplan.data.scene import Scene, SceneError

AV2_TYPES = {
    "vehicle": (
        "REGULAR_VEHICLE",
        "LARGE_VEHICLE",
        "BUS",
        "SCHOOL_BUS",
        "ARTICULATED_BUS",
        "BOX_TRUCK",
        "TRUCK",
        "TRUCK_CAB",
        "VEHICULAR_TRAILER",
        "RAILED_VEHICLE",
    ),
    "pedestrian": ("PEDESTRIAN", "STROLLER", "WHEELCHAIR", "OFFICIAL_SIGNALER"),
    "bicycle": ("BICYCLE", "BICYCLIST", "MOTORCYCLE", "MOTORCYCLIST", "WHEELED_DEVICE", "WHEELED_RIDER"),
    "traffic_cone": ("CONSTRUCTION_CONE", "CONSTRUCTION_BARREL"),
    "barrier": ("BOLLARD",),
    "czone_sign": (
        "SIGN",
        "STOP_SIGN",
        "MOBILE_PEDESTRIAN_SIGN",
        "MOBILE_PEDESTRIAN_CROSSING_SIGN",
        "MESSAGE_BOARD_TRAILER",
        "TRAFFIC_LIGHT_TRAILER",
    ),
}
CATEGORY_OF = {name: CATEGORIES.index(kind) for kind, names in AV2_TYPES.items() for name in names}
GENERIC = CATEGORIES.index("generic_object")
STATIC = {CATEGORIES.index(k) for k in ("traffic_cone", "barrier", "czone_sign", "generic_object")}
FRAME_STRIDE = 5  # annotations at 10 Hz -> 2 Hz frames
HISTORY_FRAMES, FUTURE_FRAMES = 4, 10
VELOCITY_FIT_S, ACCEL_FIT_S, AGENT_VELOCITY_S = 0.15, 0.5, 0.25
ROUTE_BEHIND_S, ROUTE_AHEAD_S, ROUTE_STEP_S = 1.5, 8.0, 0.1


class Av2Error(SceneError):
    """An AV2 log or scenario is missing or malformed; the message names the file."""


def category_index(av2_category: str) -> int:
    return CATEGORY_OF.get(av2_category, GENERIC)


def _yaw(qw, qx, qy, qz):
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy**2 + qz**2))


def _rotation(qw, qx, qy, qz) -> np.ndarray:
    """Rotation matrices [..., 3, 3] of scalar-first unit quaternions."""
    return np.stack(
        [
            np.stack([1 - 2 * (qy**2 + qz**2), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)], -1),
            np.stack([2 * (qx * qy + qw * qz), 1 - 2 * (qx**2 + qz**2), 2 * (qy * qz - qw * qx)], -1),
            np.stack([2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx**2 + qy**2)], -1),
        ],
        -2,
    )


def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        -1,
    )


class EgoTrack:
    """The ~200 Hz ego poses of a log: exact lookups, quadratic-fit derivatives, interpolation."""

    def __init__(self, table):
        order = np.argsort(table["timestamp_ns"].to_numpy())
        self.t_ns = table["timestamp_ns"].to_numpy()[order]
        self.q = np.stack([table[c].to_numpy()[order] for c in ("qw", "qx", "qy", "qz")], -1)
        self.xyz = np.stack([table[c].to_numpy()[order] for c in ("tx_m", "ty_m", "tz_m")], -1)
        self.heading = _yaw(*self.q.T)
        self.rotation = _rotation(*self.q.T)

    def index(self, t_ns: int) -> int:
        i = int(np.searchsorted(self.t_ns, t_ns))
        if i >= len(self.t_ns) or self.t_ns[i] != t_ns:
            i = int(np.clip(i, 1, len(self.t_ns) - 1))
            i = i if abs(self.t_ns[i] - t_ns) < abs(self.t_ns[i - 1] - t_ns) else i - 1
        return i

    def _fit(self, t_ns: int, half_window_s: float) -> np.ndarray:
        """Quadratic coefficients [3 (c0, c1, c2), 2 (x, y)] of the path around t (seconds)."""
        t = (self.t_ns - t_ns) * 1e-9
        near = np.abs(t) <= half_window_s + 1e-9
        return np.polynomial.polynomial.polyfit(t[near], self.xyz[near, :2], 2)

    def state(self, t_ns: int) -> np.ndarray:
        """[7] x, y, heading, vx, vy, ax, ay (body frame at the rear axle)."""
        i = self.index(t_ns)
        h = self.heading[i]
        velocity = self._fit(t_ns, VELOCITY_FIT_S)[1]
        accel = 2.0 * self._fit(t_ns, ACCEL_FIT_S)[2]
        c, s = np.cos(h), np.sin(h)
        body = lambda v: (c * v[0] + s * v[1], -s * v[0] + c * v[1])  # noqa: E731
        return np.array([self.xyz[i, 0], self.xyz[i, 1], h, *body(velocity), *body(accel)])

    def poses_between(self, start_ns: int, end_ns: int, step_s: float) -> np.ndarray:
        """Poses [N, 3] every step from start to end (clipped to the log), interpolated."""
        start_ns, end_ns = max(start_ns, int(self.t_ns[0])), min(end_ns, int(self.t_ns[-1]))
        times = np.arange(start_ns, end_ns + 1, int(step_s * 1e9))
        x = np.interp(times, self.t_ns, self.xyz[:, 0])
        y = np.interp(times, self.t_ns, self.xyz[:, 1])
        h = np.interp(times, self.t_ns, np.unwrap(self.heading))
        return np.column_stack([x, y, np.arctan2(np.sin(h), np.cos(h))])


def _read_feather(path: Path):
    try:
        return feather.read_table(path)
    except FileNotFoundError:
        raise Av2Error(f"{path}: no such file") from None
    except Exception as error:  # pyarrow raises several types for a corrupt file
        raise Av2Error(f"{path}: not a readable Feather file ({error})") from None


def _annotations_path(log_dir: Path) -> Path:
    for name in ("annotations.feather", "annotations_with_ego.feather"):
        if (log_dir / name).exists():
            return log_dir / name
    raise Av2Error(f"{log_dir}: no annotations.feather or annotations_with_ego.feather")


def _map_path(log_dir: Path) -> Path:
    found = sorted((log_dir / "map").glob("log_map_archive_*.json")) or sorted(log_dir.glob("log_map_archive_*.json"))
    if not found:
        raise Av2Error(f"{log_dir}: no map/log_map_archive_*.json")
    return found[0]


class SensorLog:
    """One AV2 sensor-dataset log, converted lazily window by window."""

    def __init__(self, log_dir: str | Path):
        self.dir = Path(log_dir)
        if not self.dir.is_dir():
            raise Av2Error(f"{self.dir}: no such AV2 log folder")
        self.log_id = self.dir.name
        table = _read_feather(_annotations_path(self.dir))
        required = {
            "timestamp_ns",
            "track_uuid",
            "category",
            "length_m",
            "width_m",
            "height_m",
            "qw",
            "qx",
            "qy",
            "qz",
            "tx_m",
            "ty_m",
            "tz_m",
        }
        missing = required - set(table.column_names)
        if missing:
            raise Av2Error(f"{_annotations_path(self.dir)}: missing columns {sorted(missing)}")
        keep = np.array([c != "EGO_VEHICLE" for c in table["category"].to_pylist()])
        self.ann = {name: np.asarray(table[name].to_numpy(zero_copy_only=False))[keep] for name in required}
        self.ego = EgoTrack(_read_feather(self.dir / "city_SE3_egovehicle.feather"))
        self.map_file = _map_path(self.dir)
        self.map: Av2Map = load_av2_map(self.map_file)
        self.ann_times = np.unique(self.ann["timestamp_ns"])
        self.frames = self.ann_times[::FRAME_STRIDE]
        self._city = self._boxes_in_city()

    def _boxes_in_city(self) -> dict[str, np.ndarray]:
        a = self.ann
        rows = np.array([self.ego.index(int(t)) for t in a["timestamp_ns"]])
        rotation = self.ego.rotation[rows]
        local = np.stack([a["tx_m"], a["ty_m"], a["tz_m"]], -1)
        xyz = np.einsum("nij,nj->ni", rotation, local) + self.ego.xyz[rows]
        q = _quaternion_product(self.ego.q[rows], np.stack([a["qw"], a["qx"], a["qy"], a["qz"]], -1))
        return {"xy": xyz[:, :2], "heading": _yaw(*q.T)}

    def window_centres(self, frame_interval: int | None = 1) -> list[int]:
        """Current-frame indices j of the windows (NAVSIM SceneFilter: None = non-overlapping)."""
        length = HISTORY_FRAMES + FUTURE_FRAMES
        step = length if frame_interval is None else frame_interval
        return [start + HISTORY_FRAMES - 1 for start in range(0, len(self.frames) - length + 1, step)]

    def token(self, j: int) -> str:
        return f"av2_{self.log_id[:8]}_j{j:02d}"

    def scene(self, j: int) -> Scene:
        if not HISTORY_FRAMES - 1 <= j < len(self.frames) - FUTURE_FRAMES:
            raise IndexError(f"{self.log_id}: frame {j} has no full window ({len(self.frames)} frames)")
        frames = self.frames[j - HISTORY_FRAMES + 1 : j + FUTURE_FRAMES + 1]
        now_ns = int(self.frames[j])
        ego_states = np.stack([self.ego.state(int(t)) for t in frames[:HISTORY_FRAMES]])
        future = np.stack([self.ego.state(int(t))[:3] for t in frames[HISTORY_FRAMES:]])
        human = absolute_to_relative(ego_states[-1, :3], future)
        agents = self._agents(frames[HISTORY_FRAMES - 1 :])
        route_poses = self.ego.poses_between(
            now_ns - int(ROUTE_BEHIND_S * 1e9), now_ns + int(ROUTE_AHEAD_S * 1e9), ROUTE_STEP_S
        )
        lanes = match_route(route_poses, self.map)
        blocks = {lane.id: lane.roadblock_id for lane in self.map.data.lanes}
        route = tuple(dict.fromkeys(blocks[lane] for lane in lanes))
        return Scene(
            token=self.token(j),
            log_name=self.log_id,
            map_name=self.map_file.stem,
            source="av2",
            timestamp_us=now_ns // 1000,
            ego_times=np.arange(-HISTORY_FRAMES + 1, 1) * 0.5,
            ego_states=ego_states,
            **agents,
            map=self.map.data,
            route_roadblock_ids=route,
            human_future=human,
            previous_ego=ego_states[-2].copy(),
            previous_token=self.token(j - 1),
            driving_command=3,
            tags=("real", "argoverse2", self.log_id),
        ).validate()

    def scenes(self, frame_interval: int | None = 1) -> list[Scene]:
        return [self.scene(j) for j in self.window_centres(frame_interval)]

    def _agents(self, frames: np.ndarray) -> dict:
        a, city = self.ann, self._city
        in_window = np.isin(a["timestamp_ns"], frames)
        tracks = sorted(set(a["track_uuid"][in_window].tolist()))
        count, steps = len(tracks), len(frames)
        poses = np.zeros((count, steps, 3))
        velocities = np.zeros((count, steps, 2))
        valid = np.zeros((count, steps), bool)
        sizes = np.zeros((count, 3))
        categories = np.zeros(count, np.int64)
        by_track: dict[str, np.ndarray] = {}
        for track in tracks:
            by_track[track] = np.flatnonzero(a["track_uuid"] == track)
        for i, track in enumerate(tracks):
            rows = by_track[track]
            times = a["timestamp_ns"][rows]
            first = True
            for k, frame in enumerate(frames):
                hit = rows[times == frame]
                if not len(hit):
                    continue
                r = hit[0]
                if first:
                    sizes[i] = (a["length_m"][r], a["width_m"][r], a["height_m"][r])
                    categories[i] = category_index(str(a["category"][r]))
                    first = False
                poses[i, k] = (*city["xy"][r], city["heading"][r])
                valid[i, k] = True
                if categories[i] not in STATIC:
                    near = rows[np.abs((times - frame) * 1e-9) <= AGENT_VELOCITY_S + 1e-6]
                    if len(near) > 1:
                        t = (a["timestamp_ns"][near] - frame) * 1e-9
                        velocities[i, k] = np.polynomial.polynomial.polyfit(t, city["xy"][near], 1)[1]
        return dict(
            agent_ids=tuple(tracks),
            agent_categories=categories,
            agent_sizes=sizes,
            agent_times=np.arange(steps) * 0.5,
            agent_poses=poses,
            agent_velocities=velocities,
            agent_valid=valid,
        )
