"""The logged human acts only on what it could see: removing an agent from t_s on leaves
its poses up to t_s + its reaction time unchanged, and so does blanking everything it did not
perceive; the clairvoyant human of split version 1 (kept in `tests/frozen/synthetic_v1.py`) fails both."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest
import shapely

from navplan.data import synthetic
from navplan.data.causal_human import DT, STEPS, Perception, hidden_from, perceived_at
from navplan.data.geometry import absolute_to_relative
from navplan.data.synthetic import PAST_STEPS, REACTION_STEPS, cut_sample, human_poses, reaction_time_s, split_size
from tests.frozen import synthetic_v1

CUT_TIMES = (0.0, 0.7, 1.5, 2.4, 3.4)  # s; five cuts of every agent
SCENES = [("synthetic-mini", i) for i in range(split_size("synthetic-mini"))] + [
    ("synthetic-test", i)
    for i in range(100)  # 136 scenes, 147 cuts at t = 0 that move the human
]


def _compared_steps(t_s: float, reaction_s: float) -> int:
    """The last 10 Hz step at or before t_s + reaction time."""
    return min(STEPS, math.floor((t_s + reaction_s) / DT + 1e-9))


def _cut_effects(poses_of, scenes, reaction_of) -> tuple[list[tuple], int]:
    """(violations, cuts at t_s = 0 that moved the human at all); a violation is a cut that moved
    the human before t_s + reaction time, as (scene, agent, t_s, metres)."""
    found, moved = [], 0
    for split, index in scenes:
        base, agents = poses_of(split, index, None)
        for agent in agents:
            for t_s in CUT_TIMES:
                k = _compared_steps(t_s, reaction_of(split, index))
                cut, _ = poses_of(split, index, (agent, t_s), STEPS if t_s == 0.0 else k)
                worst = float(np.max(np.abs(cut[: k + 1, :2] - base[: k + 1, :2])))
                if worst > 1e-9:
                    found.append((f"{split}-{index}", agent, t_s, worst))
                if t_s == 0.0:
                    moved += int(np.max(np.abs(cut[:, :2] - base[:, :2])) > 1e-6)
    return found, moved


def _causal_poses(split, index, cut, steps=STEPS):
    """The human's poses; a cut removes the agent and blanks its states (NaN) from t_s on, so a
    human that read them anyway would drive otherwise."""
    draft = synthetic._draft(split, index)
    ids = synthetic._agent_ids(draft.kinds)
    if cut is None:
        return draft.human.drive().poses, ids
    agent, t_s = cut
    return draft.human_in(draft.world.without(ids.index(agent), cut_sample(t_s))).drive(steps=steps).poses, ids


def test_removing_an_agent_never_changes_the_human_before_it_could_react():
    violations, moved = _cut_effects(_causal_poses, SCENES, reaction_time_s)
    assert not violations, f"{len(violations)} cuts changed the past, first {violations[:3]}"
    assert moved >= 100  # and agents matter: removing one at t = 0 changes what the human does later


def test_human_poses_with_a_cut_is_the_public_form_of_the_same_check():
    scene = synthetic.generate_scene("synthetic-mini", 2)
    base = human_poses("synthetic-mini", 2)
    cut = human_poses("synthetic-mini", 2, cut=(scene.agent_ids[0], 1.0))
    k = _compared_steps(1.0, reaction_time_s("synthetic-mini", 2))
    np.testing.assert_allclose(cut[: k + 1], base[: k + 1], atol=1e-9)
    np.testing.assert_allclose(base[0, :2], scene.ego[:2], atol=1e-9)
    with pytest.raises(KeyError, match="no agent 'nobody'"):
        human_poses("synthetic-mini", 2, cut=("nobody", 1.0))


def _old_world(split, index):
    v1 = synthetic_v1
    seed, size = v1.SPLITS[split]
    rng = v1._rng(seed, index)
    tag = v1._tag_schedule(seed, size)[index]
    if tag == "intersection_semantic":
        _, path, s0, v0, limit, actors, *_, stop_at, _ = v1._intersection_scene(rng)
    else:
        _, path, s0, v0, limit, actors, *_ = v1._road_scene(rng, tag)
        stop_at = None
    return path, s0, v0, limit, actors, stop_at, v1._simulate_actors(actors)


def _old_poses(split, index, cut, steps=STEPS, hidden=None):
    """The version-1 human in version-1 scenes; a cut, or the `hidden` [A] agents, move 1 km away."""
    v1 = synthetic_v1
    path, s0, v0, limit, actors, stop_at, poses = _old_world(split, index)
    ids = tuple(f"{a.kind}_{i}" for i, a in enumerate(actors))
    sizes = np.array([v1.SIZES[a.kind] for a in actors]).reshape(-1, 3)
    obstacles = poses[:, :, :2].copy()
    if cut is not None:
        agent, t_s = cut
        obstacles[ids.index(agent), math.ceil(t_s / DT - 1e-9) :] += 1000.0
    if hidden is not None:
        obstacles[hidden] += 1000.0
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
    drive_path = np.concatenate([v1._interp_path(path, np.array([s0])), path[arc >= s0 - 1e-9][1:]])
    stop = None if stop_at is None else stop_at - s0
    return v1._drive_human(drive_path, v0, limit, obstacles, sizes[:, 1] / 2, sizes[:, 0] / 2, stop), ids


def test_the_clairvoyant_human_of_version_1_fails_the_same_check():
    reaction = REACTION_STEPS[0] * DT  # the shortest reaction time the causal human may have
    violations, _ = _cut_effects(_old_poses, [("synthetic-mini", i) for i in range(12)], lambda split, index: reaction)
    assert len({v[0] for v in violations}) >= 3, violations


def _unperceived(draft, perceived: np.ndarray) -> np.ndarray:
    """[A, S]: the samples of moving agents the human did not perceive (or never read)."""
    tau, past = draft.reaction_steps, draft.world.past_steps
    read = np.zeros_like(draft.world.present)
    for k in range(STEPS):
        read[:, past + k - tau] = perceived[k]
    return ~read & ~draft.world.static[:, None]


@pytest.mark.parametrize("perception", [Perception(), Perception(radius_m=30.0, count=2)])
def test_what_the_human_did_not_perceive_does_not_change_it(perception):
    """Every sample of a moving agent it did not perceive (occluded, beyond the radius or the count,
    or never read) removed and blanked to NaN: the same drive, to the last bit."""
    for split, index in SCENES:
        draft = synthetic._draft(split, index)
        base = draft.human.drive(perception=perception)
        edited = draft.human_in(draft.world.hiding(_unperceived(draft, base.perceived))).drive(perception=perception)
        np.testing.assert_array_equal(edited.poses, base.poses, err_msg=f"{split}-{index}")
        assert np.array_equal(edited.perceived, base.perceived), f"{split}-{index}"


def test_the_clairvoyant_human_of_version_1_reads_what_its_observation_lacks():
    """The second check's negative control: agents missing from the frame's observation (occluded,
    or beyond its radius) moved away change the version-1 human."""
    changed = 0
    for index in range(split_size("synthetic-mini")):
        scene = synthetic_v1.generate_scene("synthetic-mini", index)
        if not scene.num_agents:
            continue
        far = np.hypot(*(scene.agent_poses[:, 0, :2] - scene.ego[:2]).T) > 80.0
        hidden = np.asarray(scene.agent_occluded, bool) | far
        if hidden.any():
            base, _ = _old_poses("synthetic-mini", index, None)
            edited, _ = _old_poses("synthetic-mini", index, None, hidden=hidden)
            changed += int(np.max(np.abs(edited - base)) > 1e-9)
    assert changed >= 2


def test_line_of_sight_is_shapelys_segment_box_intersection():
    rng = np.random.default_rng(0)
    local = np.array([[2.4, 1.0], [-2.4, 1.0], [-2.4, -1.0], [2.4, -1.0]])
    corners = []
    for _ in range(30):
        h = rng.uniform(-np.pi, np.pi)
        rotation = np.array([[np.cos(h), np.sin(h)], [-np.sin(h), np.cos(h)]])
        corners.append(local @ rotation + rng.uniform(-30, 30, 2))
    corners = np.array(corners)
    targets = rng.uniform(-40, 40, (200, 2))
    eye = np.array([0.5, -0.3])
    owners = rng.integers(0, 200, 30)  # each box is some target's own, which never hides it
    got = hidden_from(eye, targets, corners, owners)
    boxes = shapely.polygons(corners)
    for i, target in enumerate(targets):
        hits = shapely.intersects(boxes, shapely.LineString([eye, target])) & (owners != i)
        assert got[i] == hits.any(), i
    assert 10 < got.sum() < 190


def test_the_observation_shows_the_agents_the_human_perceives_at_the_frame():
    from navplan.envs.observation import ObservationConfig, observed_agents

    for split, index in SCENES[:120]:
        scene = synthetic.generate_scene(split, index)
        draft = synthetic._draft(split, index)
        ego = draft.human.drive(steps=0).poses[0]
        seen = perceived_at(draft.world, PAST_STEPS, ego, draft.human.corners, draft.human.occluders, Perception())
        assert set(observed_agents(scene, ObservationConfig())) == set(np.flatnonzero(seen)), scene.token


def test_every_foreseeable_hazard_shows_itself_at_the_frame():
    """A braking leader is already slowing in its history, a crossing pedestrian is visible and
    already walking, a merging car already moves sideways toward the ego's lane."""
    checked = defaultdict(int)
    for split, index in SCENES:
        scene = synthetic.generate_scene(split, index)
        if "unforeseeable" in scene.tags:
            continue
        speeds_then = np.hypot(*np.moveaxis(scene.agent_history_velocities, -1, 0))  # [A, P]
        speeds_now = np.hypot(*scene.agent_velocities[:, 0].T)
        rel = absolute_to_relative(scene.ego[:3], scene.agent_poses[:, 0])
        for i, agent in enumerate(scene.agent_ids):
            if agent.startswith("pedestrian"):
                assert speeds_now[i] > 0.5 and not scene.agent_occluded[i], (scene.token, agent)
                checked["pedestrian"] += 1
        if "lead_braking" in scene.tags:
            ahead = [i for i, a in enumerate(scene.agent_ids) if a.startswith("vehicle") and rel[i, 0] > 0]
            braking = [i for i in ahead if speeds_then[i, 0] > speeds_now[i] + 1.0]
            assert braking, scene.token  # a vehicle ahead slowed by over 1 m/s in the last 2 s (curves: any lane)
            checked["lead_braking"] += 1
        if "merging_vehicle" in scene.tags:  # in the frame of the ego's route (the roads curve)
            human = synthetic._draft(split, index).human
            across, across_speed = human.across[:, PAST_STEPS], human.across_speed[:, PAST_STEPS]
            toward = [
                i
                for i, a in enumerate(scene.agent_ids)
                if a.startswith("vehicle") and abs(across[i]) > 0.3 and across_speed[i] * across[i] < -0.09
            ]
            assert toward, scene.token  # already closing on the ego's lane at over 0.3 m/s per metre off
            checked["merging"] += 1
    assert min(checked["pedestrian"], checked["merging"], checked["lead_braking"]) >= 10, checked


def test_reaction_times_and_unforeseeable_share():
    for split in synthetic.SPLITS:
        drafts = [synthetic._draft(split, i) for i in range(min(split_size(split), 120))]
        times = {d.reaction_steps * DT for d in drafts}
        assert min(times) >= 0.5 - 1e-9 and max(times) <= 1.0 + 1e-9 and len(times) >= 4, split
        unforeseeable = sum("unforeseeable" in d.tags for d in drafts)
        assert unforeseeable <= 0.1 * len(drafts) and (unforeseeable > 0 or len(drafts) < 120), (split, unforeseeable)


def test_human_keeps_to_the_road_and_drives_well_on_every_foreseeable_tag():
    from navplan.scoring.planning.baselines import human_plan
    from navplan.scoring.scorer import score

    per_tag = defaultdict(list)
    for split, index in SCENES[:136]:
        scene = synthetic.generate_scene(split, index)
        result = score(scene, human_plan(scene)[None], "v1")
        assert result.DAC[0] == 1.0, scene.token
        if "unforeseeable" not in scene.tags:
            for tag in scene.tags:
                per_tag[tag].append(result.PDMS[0])
    common = {tag: values for tag, values in per_tag.items() if len(values) >= 10}
    assert set(synthetic.TAGS) <= set(common)  # the six families and every hazard tag with 10 scenes or more
    for tag, values in common.items():
        assert np.mean(values) >= 0.85, (tag, np.mean(values))


FRAME_ONLY_SCENES = [("synthetic-val", i) for i in range(24)]


def _frame_only_inputs(split: str, index: int):
    from navplan.data.causal_human import frame_only_world

    draft = synthetic._draft(split, index)
    now = draft.human.path.at(np.array([draft.s0]))[0]
    return draft, now, frame_only_world(draft.world, now)


@pytest.mark.parametrize(("split", "index"), FRAME_ONLY_SCENES[:8])
def test_the_frame_only_human_never_reads_the_logged_future(split, index):
    """Any change to every agent's logged states after t = 0 leaves the frame-only world and its
    human's drive unchanged; removing an agent the observation does not show at t = 0 does too."""
    from dataclasses import replace

    from navplan.data.causal_human import frame_only_world

    draft, now, world = _frame_only_inputs(split, index)
    later = slice(draft.world.past_steps + 1, None)
    xy = draft.world.xy.copy()
    xy[:, later] += np.random.default_rng(index).normal(scale=5.0, size=xy[:, later].shape)
    velocity = draft.world.velocity.copy()
    velocity[:, later] *= -1.0
    edited = frame_only_world(replace(draft.world, xy=xy, velocity=velocity), now)
    np.testing.assert_array_equal(edited.xy, world.xy)
    np.testing.assert_array_equal(draft.human_in(edited).drive().poses, draft.human_in(world).drive().poses)
    unseen = np.flatnonzero(~world.present[:, draft.world.past_steps])
    assert not world.present[unseen].any()  # an agent hidden now is absent throughout


def test_the_frame_only_forecast_is_the_history_acceleration_until_the_agent_stops():
    for split, index in FRAME_ONLY_SCENES:
        draft, now, world = _frame_only_inputs(split, index)
        n = draft.world.past_steps
        v_now = np.hypot(*draft.world.velocity[:, n].T)
        v_then = np.hypot(*draft.world.velocity[:, n - 5].T)
        moving = world.present[:, n] & draft.world.vehicle & ~draft.world.static & (v_now > 1.0)
        for a in np.flatnonzero(moving):
            accel = (v_now[a] - v_then[a]) / 0.5
            t = 1.0  # 10 samples after now
            stop = v_now[a] / -accel if accel < 0 else np.inf
            moved = min(t, stop)
            expected = v_now[a] * moved + 0.5 * accel * moved**2
            travelled = np.hypot(*(world.xy[a, n + 10] - world.xy[a, n]))
            assert travelled == pytest.approx(expected, abs=1e-9)
            assert world.accel[a, n] == pytest.approx(accel)
            if abs(accel) > 0.2:
                return  # a changing speed was checked
    pytest.fail("no agent changed speed over its last history keyframe in these scenes")


def test_the_frame_only_human_drives_as_the_human_where_the_frame_tells_all_and_not_everywhere():
    same, differ = 0, 0
    for split, index in FRAME_ONLY_SCENES:
        frame_only = synthetic.frame_only_human_poses(split, index)
        logged = human_poses(split, index)
        assert np.allclose(frame_only[0], logged[0])  # the same start
        if np.allclose(frame_only, logged):
            same += 1
        else:
            differ += 1
    assert same > 0 and differ > 0, (same, differ)
