"""The logged human acts only on what it could see (issue 24): removing an agent from t_s on leaves
its poses up to t_s + its reaction time unchanged, and so does editing what it did not perceive;
the clairvoyant human of split version 1 (kept in `tests/synthetic_v1.py`) fails the first test."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest

from navplan.envs.data import synthetic
from navplan.envs.data.causal_human import DT, STEPS, Perception, perceived_at
from navplan.envs.data.synthetic import (
    PAST_STEPS,
    REACTION_STEPS,
    UNFORESEEABLE,
    human_poses,
    reaction_time_s,
    split_size,
)
from tests import synthetic_v1

CUT_TIMES = (0.0, 0.7, 1.5, 2.4, 3.4)  # s; five cuts of every agent
SCENES = [("synthetic-mini", i) for i in range(split_size("synthetic-mini"))] + [
    ("synthetic-test", i) for i in range(200)
]


def _compared_steps(t_s: float, reaction_s: float) -> int:
    """The last 10 Hz step at or before t_s + reaction time."""
    return min(STEPS, math.floor((t_s + reaction_s) / DT + 1e-9))


def _cut_violations(poses_of, scenes, reaction_of) -> list[tuple]:
    """(scene, agent, t_s, metres) wherever a cut moved the human before t_s + reaction time."""
    found = []
    for split, index in scenes:
        base, agents = poses_of(split, index, None)
        for agent in agents:
            for t_s in CUT_TIMES:
                k = _compared_steps(t_s, reaction_of(split, index))
                cut, _ = poses_of(split, index, (agent, t_s), steps=k)
                worst = float(np.max(np.abs(cut[: k + 1, :2] - base[: k + 1, :2])))
                if worst > 1e-9:
                    found.append((f"{split}-{index}", agent, t_s, worst))
    return found


def _causal_poses(split, index, cut, steps=STEPS):
    draft = synthetic._draft(split, index)
    ids = synthetic._agent_ids(draft.kinds)
    if cut is None:
        return draft.human.drive().poses, ids
    agent, t_s = cut
    present = draft.world.without(ids.index(agent), PAST_STEPS + math.ceil(t_s / DT - 1e-9))
    return draft.human.drive(present, steps=steps).poses, ids


def test_removing_an_agent_never_changes_the_human_before_it_could_react():
    violations = _cut_violations(_causal_poses, SCENES, reaction_time_s)
    assert not violations, f"{len(violations)} cuts changed the past, first {violations[:3]}"


def test_human_poses_with_a_cut_is_the_public_form_of_the_same_check():
    scene = synthetic.generate_scene("synthetic-mini", 2)
    base = human_poses("synthetic-mini", 2)
    agent = scene.agent_ids[0]
    cut = human_poses("synthetic-mini", 2, cut=(agent, 1.0))
    k = _compared_steps(1.0, reaction_time_s("synthetic-mini", 2))
    np.testing.assert_allclose(cut[: k + 1], base[: k + 1], atol=1e-9)
    np.testing.assert_allclose(base[0, :2], scene.ego[:2], atol=1e-9)
    with pytest.raises(KeyError, match="no agent 'nobody'"):
        human_poses("synthetic-mini", 2, cut=("nobody", 1.0))


def _old_poses(split, index, cut, steps=STEPS):
    """The version-1 human in version-1 scenes; a cut moves the agent 1 km away from t_s on."""
    v1 = synthetic_v1
    seed, size = v1.SPLITS[split]
    rng = v1._rng(seed, index)
    tag = v1._tag_schedule(seed, size)[index]
    if tag == "intersection_semantic":
        _, path, s0, v0, limit, actors, *_, stop_at, _ = v1._intersection_scene(rng)
    else:
        _, path, s0, v0, limit, actors, *_ = v1._road_scene(rng, tag)
        stop_at = None
    poses = v1._simulate_actors(actors)
    ids = tuple(f"{a.kind}_{i}" for i, a in enumerate(actors))
    sizes = np.array([v1.SIZES[a.kind] for a in actors]).reshape(-1, 3)
    obstacles = poses[:, :, :2].copy()
    if cut is not None:
        agent, t_s = cut
        obstacles[ids.index(agent), math.ceil(t_s / DT - 1e-9) :] += 1000.0
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
    drive_path = np.concatenate([v1._interp_path(path, np.array([s0])), path[arc >= s0 - 1e-9][1:]])
    stop = None if stop_at is None else stop_at - s0
    human = v1._drive_human(drive_path, v0, limit, obstacles, sizes[:, 1] / 2, sizes[:, 0] / 2, stop)
    return human, ids


def test_the_clairvoyant_human_of_version_1_fails_the_same_check():
    reaction = REACTION_STEPS[0] * DT  # the shortest reaction time the causal human may have
    scenes = [("synthetic-mini", i) for i in range(12)]
    violations = _cut_violations(_old_poses, scenes, lambda split, index: reaction)
    assert len({v[0] for v in violations}) >= 3, violations


def _unperceived_removed(draft, perceived: np.ndarray) -> np.ndarray:
    """`present` with every moving agent removed at each sample the human did not perceive it."""
    tau, past = draft.reaction_steps, draft.world.past_steps
    read = np.zeros_like(draft.world.present)
    for k in range(STEPS):
        read[:, past + k - tau] = perceived[k]
    return draft.world.present & (read | draft.world.static[:, None])


@pytest.mark.parametrize("perception", [Perception(), Perception(radius_m=30.0, count=2)])
def test_what_the_human_did_not_perceive_does_not_change_it(perception):
    edited_any = 0
    for split, index in SCENES:
        draft = synthetic._draft(split, index)
        base = draft.human.drive(perception=perception)
        present = _unperceived_removed(draft, base.perceived)
        edited_any += int((present != draft.world.present).any())
        edited = draft.human.drive(present, perception=perception)
        np.testing.assert_allclose(edited.poses, base.poses, atol=1e-9, err_msg=f"{split}-{index}")
        assert np.array_equal(edited.perceived, base.perceived), f"{split}-{index}"
    assert edited_any >= len(SCENES) // 2  # the edits are real: hidden, far and uncounted agents exist


def test_the_observation_shows_the_agents_the_human_perceives_at_the_frame():
    from navplan.envs.observation import ObservationConfig, build_observation
    from navplan.envs.scoring.cache import ScoringCache

    for index in range(12):
        scene = synthetic.generate_scene("synthetic-mini", index)
        draft = synthetic._draft("synthetic-mini", index)
        obs = build_observation(ScoringCache(scene), ObservationConfig())
        ego = draft.human.drive(steps=0).poses[0]
        seen = perceived_at(draft.world, PAST_STEPS, ego, draft.human.corners, draft.human.occluders, Perception())
        assert int(obs["agents_mask"].sum()) == int(seen.sum()), index


def test_reaction_times_and_unforeseeable_share():
    for split in synthetic.SPLITS:
        drafts = [synthetic._draft(split, i) for i in range(min(split_size(split), 120))]
        times = {d.reaction_steps * DT for d in drafts}
        assert min(times) >= 0.5 - 1e-9 and max(times) <= 1.0 + 1e-9, split
        unforeseeable = sum("unforeseeable" in d.tags for d in drafts)
        assert unforeseeable <= 0.1 * len(drafts), (split, unforeseeable)
    assert set(UNFORESEEABLE) == {"occlusion_dense_clutter", "lead_braking"}


def test_human_keeps_to_the_road_and_drives_well_on_every_foreseeable_tag():
    from navplan.envs.planning.baselines import human_plan
    from navplan.envs.scoring.scorer import score

    per_tag = defaultdict(list)
    for split, index in SCENES[:136]:
        scene = synthetic.generate_scene(split, index)
        result = score(scene, human_plan(scene)[None], "v1")
        assert result.DAC[0] == 1.0, scene.token
        if "unforeseeable" not in scene.tags:
            for tag in scene.tags:
                per_tag[tag].append(result.PDMS[0])
    for tag in synthetic.TAGS:
        assert np.mean(per_tag[tag]) >= 0.85, (tag, np.mean(per_tag[tag]))
