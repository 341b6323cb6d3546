"""`synthetic-hard`: the embedded two-stage split, laid out as NAVSIM v2's navhard.

Each group is one world of the generator (its families, its traffic and its human), simulated to
9 s, seen from ten frames, as navhard's groups are:

- stage one, original frames: the frame now (t = 0) and the frame 0.5 s before it, with the logged
  human (the human's log before t = 0 is its constant speed, after it its own drive);
- stage two, synthetic frames: four follow-ups, each a pair at 4 s and 3.5 s, whose ego starts where
  a perturbed version of the human's 4 s plan ended: the human's own endpoint, 0.75 m to its left and
  to its right (0.25 m, or none, where that would leave the drivable area), and 20 % behind it at 80 %
  of its speed; each pair's earlier frame lies 0.5 s back along its lane at the same speed. The
  agents replay the same world; a follow-up's human starts from its ego, drives as the logged human
  would and blends the lateral offset away within 15 m or 2 s (it is for the human planner: synthetic frames
  carry no human filter, as in NAVSIM).

Tokens are as NAVSIM's: 16 hex digits for original frames, 17 for synthetic ones; the group's frames
share its log name; `two_stage_mapping()` is navsim's `reactive_all_mapping` of the split.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely

from navplan.data.causal_human import STEPS, Human
from navplan.data.constants import EGO_HALF_WIDTH, EGO_LENGTH, EGO_REAR_LENGTH
from navplan.data.scene import Scene
from navplan.data.scene_source import indexed
from navplan.data.synthetic import SPLIT_VERSION, draft_of, interp_path, scene_at

SPLIT = "synthetic-hard"
SEED, GROUPS = 20261225, 200
STAGE_TWO_STEP = 40  # the follow-ups start 4 s after the frame
FRAME_STEP = 5  # 0.5 s between a frame and the one before it
FOLLOW_UPS = (("human", 0.0, 1.0), ("left", 0.75, 1.0), ("right", -0.75, 1.0), ("behind", 0.0, 0.8))
"""(name, lateral offset m, share of the human's progress and speed) of each follow-up's start."""
MERGE_M, MERGE_S = 15.0, 2.0  # a follow-up's human is back on its lane after 15 m or 2 s, what comes first
FRAMES_PER_GROUP = 2 + 2 * len(FOLLOW_UPS)


def group_tokens(group: int) -> list[str]:
    """The group's ten tokens: stage one now, prev, then each follow-up's now and prev."""
    names = ["now", "prev"] + [f"{name}/{frame}" for name, _, _ in FOLLOW_UPS for frame in ("now", "prev")]
    return [_token(group, name, 16 if i < 2 else 17) for i, name in enumerate(names)]


def _token(group: int, name: str, digits: int) -> str:
    return hashlib.sha256(f"{SPLIT}/{SPLIT_VERSION}/{group}/{name}".encode()).hexdigest()[:digits]


def two_stage_mapping(groups: int = GROUPS) -> list[list]:
    """navsim's `reactive_all_mapping` of the first `groups` groups: [now, prev, [[now_i, prev_i], ...]]."""
    out = []
    for group in range(groups):
        tokens = group_tokens(group)
        out.append([tokens[0], tokens[1], [[tokens[i], tokens[i + 1]] for i in range(2, len(tokens), 2)]])
    return out


@dataclass(frozen=True)
class _Start:
    """A follow-up's ego in the draft's own frame: arc length, lateral offset, speed."""

    arc: float
    lateral: float
    speed: float


@lru_cache(maxsize=2)
def _group(group: int):
    """The draft (world to 9 s), its human's drive, and the follow-ups' starts."""
    draft = draft_of(SEED, GROUPS, group, STEPS + STAGE_TWO_STEP)
    drive = draft.human.drive()
    arc4, speed4 = drive.arc[STAGE_TWO_STEP], drive.speeds[STAGE_TWO_STEP]
    rings = [b.polygon for b in draft.map_data.roadblocks if not b.connector]
    rings += [a.polygon for a in draft.map_data.intersections]
    drivable = np.array([shapely.Polygon(r) for r in rings])  # DAC's rule: each corner in some polygon, no union
    starts = []
    for _, lateral, share in FOLLOW_UPS:
        arc = draft.s0 + share * (arc4 - draft.s0)
        for offset in (lateral, lateral / 3.0, 0.0):  # the largest that keeps the ego box on the road
            if _on_road(draft, drivable, arc, offset):
                break
        starts.append(_Start(arc, offset, share * speed4))
    return draft, drive, starts


def _local_pose(draft, arc: float, lateral: float) -> np.ndarray:
    pose = interp_path(draft.path, np.array([arc]))[0]
    pose[:2] += lateral * np.array([-np.sin(pose[2]), np.cos(pose[2])])
    return pose


def _on_road(draft, drivable, arc: float, lateral: float) -> bool:
    x, y, h = _local_pose(draft, arc, lateral)
    c, s = np.cos(h), np.sin(h)
    local = np.array([[-EGO_REAR_LENGTH, -EGO_HALF_WIDTH], [EGO_LENGTH - EGO_REAR_LENGTH, EGO_HALF_WIDTH]])
    corners = [(x + c * u - s * v, y + s * u + c * v) for u in local[:, 0] for v in local[:, 1]]
    world = draft.to_global(np.array([[cx, cy, 0.0] for cx, cy in corners]))[:, :2]
    inside = shapely.contains_xy(drivable[:, None], world[None, :, 0], world[None, :, 1])  # [polygons, corners]
    return bool(inside.any(axis=0).all())


def _ego_states(draft, start: _Start) -> np.ndarray:
    """[4, 7] global states at -1.5, -1.0, -0.5, 0 s of a follow-up frame: back along its lane, at its
    lateral offset and speed (the earlier frame of the pair is the state at -0.5 s)."""
    local = np.stack(
        [_local_pose(draft, start.arc - back * start.speed, start.lateral) for back in (1.5, 1.0, 0.5, 0.0)]
    )
    states = np.zeros((4, 7))
    states[:, :3] = draft.to_global(local)
    states[:, 3] = start.speed
    return states


def _follow_up_human(draft, start: _Start, step: int) -> tuple[np.ndarray, float]:
    """Global poses [10, 3] every 0.5 s of the human driving from a follow-up's ego at `step` (its own
    speeds along the lane, the lateral offset blended away: MERGE_M, MERGE_S), and its acceleration then."""
    stop_at = None if draft.stop_at is None else draft.stop_at - (start.arc - draft.s0)
    human = Human(
        draft.path,
        start.arc,
        start.speed,
        draft.speed_limit,
        _shifted(draft.world, step),
        draft.reaction_steps,
        stop_at,
    )
    drive = human.drive()
    poses = drive.poses.copy()
    t = np.arange(len(poses)) * 0.1
    progress = np.maximum((drive.arc - drive.arc[0]) / MERGE_M, t / MERGE_S)  # whichever comes first
    rate = np.where(
        (drive.arc - drive.arc[0]) / MERGE_M >= t / MERGE_S, np.gradient(drive.arc, t) / MERGE_M, 1.0 / MERGE_S
    )
    fade = np.clip(progress, 0.0, 1.0)
    offset = start.lateral * (1.0 - fade**2 * (3.0 - 2.0 * fade))  # smoothstep from the offset to the lane
    sideways = np.where(progress < 1.0, -start.lateral * 6.0 * fade * (1.0 - fade) * rate, 0.0)  # d offset / dt
    poses[:, 0] -= offset * np.sin(poses[:, 2])
    poses[:, 1] += offset * np.cos(poses[:, 2])
    poses[:, 2] += np.arctan2(sideways, np.maximum(drive.speeds, 0.5))
    return draft.to_global(poses)[5::5], _acceleration(drive)


def _acceleration(drive) -> float:
    """The acceleration the human applies at its first step: the ego state's, as a log records it."""
    return float((drive.speeds[1] - drive.speeds[0]) / 0.1)


def _shifted(world, step: int):
    from dataclasses import replace

    return replace(world, past_steps=world.past_steps + step)


def hard_scene(group: int, frame: int) -> Scene:
    """Frame `frame` (0 ... 9, `group_tokens`' order) of group `group`."""
    if not 0 <= group < GROUPS or not 0 <= frame < FRAMES_PER_GROUP:
        raise IndexError(
            f"{SPLIT} has {GROUPS} groups of {FRAMES_PER_GROUP} frames; ({group}, {frame}) is out of range"
        )
    draft, drive, starts = _group(group)
    tokens = group_tokens(group)
    log_name = f"{SPLIT}-log{group:05d}"
    human = draft.to_global(drive.poses)
    if frame < 2:  # stage one: the logged frame now, or 0.5 s before it
        step = 0 if frame == 0 else -FRAME_STEP
        s_now = draft.s0 + draft.v0 * step * 0.1
        local = interp_path(draft.path, np.array([s_now]))[0]
        states = np.zeros((4, 7))
        states[:, :3] = draft.to_global(interp_path(draft.path, s_now - draft.v0 * np.array([1.5, 1.0, 0.5, 0.0])))
        states[:, 3] = draft.v0
        if frame == 0:  # the log before t = 0 is at constant speed; at t = 0 the human acts
            states[3, 5] = _acceleration(drive)
        future = human[5::5] if frame == 0 else np.concatenate([human[:1], human[5::5][:-1]])
        previous, previous_token, frame_type = (
            _previous(draft, s_now, draft.v0),
            tokens[1] if frame == 0 else None,
            "original",
        )
    else:  # stage two: a follow-up at 4 s, or the frame 0.5 s before it
        k, is_prev = divmod(frame - 2, 2)
        start = starts[k]
        step = STAGE_TWO_STEP - (FRAME_STEP if is_prev else 0)
        if is_prev:
            start = _Start(start.arc - 0.5 * start.speed, start.lateral, start.speed)
        local = _local_pose(draft, start.arc, start.lateral)
        states = _ego_states(draft, start)
        future, states[3, 5] = _follow_up_human(draft, start, step)
        previous, previous_token, frame_type = states[2].copy(), None if is_prev else tokens[frame + 1], "synthetic"
    return scene_at(
        draft,
        step,
        local,
        states,
        future,
        token=tokens[frame],
        log_name=log_name,
        previous_ego=previous,
        previous_token=previous_token,
        frame_type=frame_type,
        timestamp_us=10_000_000 + step * 100_000,
    )


def _previous(draft, s_now: float, speed: float) -> np.ndarray:
    state = np.zeros(7)
    state[:3] = draft.to_global(interp_path(draft.path, np.array([s_now - 0.5 * speed])))[0]
    state[3] = speed
    return state


class SyntheticHardScenes:
    """The split's frames as a scene source, group after group (`group_tokens` order), with its mapping."""

    name = SPLIT

    def __init__(self, groups: int | None = None):
        self.groups = GROUPS if groups is None else min(int(groups), GROUPS)
        self._index = {t: g * FRAMES_PER_GROUP + f for g in range(self.groups) for f, t in enumerate(group_tokens(g))}
        self._tokens = list(self._index)

    def __len__(self) -> int:
        return self.groups * FRAMES_PER_GROUP

    def token(self, index: int) -> str:
        return self._tokens[index]

    def scene(self, index: int) -> Scene:
        if not 0 <= index < len(self):
            raise IndexError(f"scene index {index} out of range for {SPLIT} ({len(self)} frames)")
        return hard_scene(*divmod(index, FRAMES_PER_GROUP))

    def index_of(self, token: str) -> int:
        return indexed(self._index, token, self.name)

    def two_stage_mapping(self) -> list[list]:
        return two_stage_mapping(self.groups)

    def fingerprint(self) -> dict:
        return {"kind": SPLIT, "split_version": SPLIT_VERSION, "groups": self.groups, "scenes": len(self)}
