"""Agents interpolated to 10 Hz, as NAVSIM's metric cache stores them (`_interpolate_gt_observation`).

Per track: x, y, heading (unwrapped) and velocity linearly interpolated between its first and last
keyframe; a track seen in exactly one keyframe is copied into every step; box size and type come
from the first appearance. v1 uses keyframes up to 5 s (51 steps), v2 up to 4 s (41 steps).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from navplan.data.constants import AGENT_CATEGORIES, COLLISION_STOPPED_SPEED, SIM_DT
from navplan.data.geometry import box_corners, wrap_angle
from navplan.data.scene import Scene
from navplan.scoring.box_intersection import CULL_CHUNK, box_circles, window_boxes


@dataclass(frozen=True)
class Observation:
    corners: np.ndarray  # [A, S, 4, 2] box corners FL, RL, RR, FR
    centers: np.ndarray  # [A, S, 2]
    headings: np.ndarray  # [A, S]
    velocities: np.ndarray  # [A, S, 2]
    valid: np.ndarray  # [A, S]
    is_agent: np.ndarray  # [A] vehicle / pedestrian / bicycle
    is_stopped: np.ndarray  # [A] static object, or first-appearance speed <= 0.05 m/s
    track_ids: tuple[str, ...]

    @property
    def steps(self) -> int:
        return self.valid.shape[1]

    def windows(self, reach: int) -> np.ndarray:
        """[A, C, 4] each track's bounding box over culling window c's steps plus `reach` more
        (`box_intersection.window_boxes`), built once per reach."""
        cache = self.__dict__.setdefault("_windows", {})
        if reach not in cache:
            cache[reach] = window_boxes(np.ascontiguousarray(self.corners), self.valid, CULL_CHUNK, reach)
        return cache[reach]

    def grouped(self, reach: int) -> tuple[np.ndarray, ...]:
        """(corners, circles, centers, valid, windows) with a leading plan axis of 1, as the NC and
        TTC kernels read them: every plan meets these agents."""
        return self.corners[None], self.circles[None], self.centers[None], self.valid[None], self.windows(reach)[None]

    @cached_property
    def circles(self) -> np.ndarray:
        """[A, S, 3] bounding circles of the boxes (the collision tests' cheap reject), built once."""
        return box_circles(np.ascontiguousarray(self.corners))


def interpolate_tracks(scene: Scene, horizon_s: float, dt: float = SIM_DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(poses [A, S, 3], velocities [A, S, 2], valid [A, S]) at 10 Hz from keyframes <= horizon."""
    steps = int(round(horizon_s / dt)) + 1
    times = np.arange(steps) * dt
    keep = scene.agent_times <= horizon_s + 1e-9
    key_times = scene.agent_times[keep]
    n = scene.num_agents
    poses = np.zeros((n, steps, 3))
    velocities = np.zeros((n, steps, 2))
    valid = np.zeros((n, steps), bool)
    static = ~np.isin(scene.agent_categories, list(AGENT_CATEGORIES))
    patterns = scene.agent_valid[:, keep]
    if n == 0:
        return poses, velocities, valid
    # tracks seen at the same keyframes are interpolated together (one group when every track is seen
    # throughout), with the arithmetic of one track at a time
    unique, group_of = np.unique(patterns, axis=0, return_inverse=True)
    for group, pattern in enumerate(unique):
        rows = np.flatnonzero(group_of.reshape(-1) == group)
        frames = np.flatnonzero(pattern)
        if len(frames) == 0:
            continue
        t = key_times[frames]
        values = np.concatenate(
            [scene.agent_poses[rows][:, keep][:, frames], scene.agent_velocities[rows][:, keep][:, frames]], axis=2
        )  # [R, F, 5]
        values[static[rows], :, 3:] = 0.0
        if len(frames) == 1:
            poses[rows], velocities[rows], valid[rows] = values[:, :1, :3], values[:, :1, 3:], True
            continue
        values[:, :, 2] = np.unwrap(values[:, :, 2], axis=1)
        inside = np.flatnonzero((times >= t[0] - 1e-9) & (times <= t[-1] + 1e-9))
        q = times[inside]
        hi = np.clip(np.searchsorted(t, q), 1, len(t) - 1)
        lo = hi - 1
        slope = (values[:, hi] - values[:, lo]) / (t[hi] - t[lo])[None, :, None]
        interp = slope * (q - t[lo])[None, :, None] + values[:, lo]
        interp[..., 2] = wrap_angle(interp[..., 2])
        cells = (rows[:, None], inside[None, :])
        poses[cells], velocities[cells], valid[cells] = interp[..., :3], interp[..., 3:], True
    return poses, velocities, valid


def build_observation(scene: Scene, horizon_s: float, drop: np.ndarray | None = None) -> Observation:
    """The scoring observation; `drop` [A] removes tracks from every step (v2 log replay)."""
    poses, velocities, valid = interpolate_tracks(scene, horizon_s)
    if drop is not None:
        valid = valid & ~drop[:, None]
    half_length = scene.agent_sizes[:, 0, None] / 2.0
    half_width = scene.agent_sizes[:, 1, None] / 2.0
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    corners = box_corners(poses[..., 0], poses[..., 1], c, s, half_length, half_width)[..., :4, :]
    is_agent = np.isin(scene.agent_categories, list(AGENT_CATEGORIES))
    first = np.argmax(valid, axis=1) if scene.num_agents else np.zeros(0, int)
    first_speed = np.hypot(*velocities[np.arange(scene.num_agents), first].T) if scene.num_agents else np.zeros(0)
    is_stopped = ~is_agent | (first_speed <= COLLISION_STOPPED_SPEED)
    return Observation(
        corners, poses[..., :2].copy(), poses[..., 2].copy(), velocities, valid, is_agent, is_stopped, scene.agent_ids
    )
