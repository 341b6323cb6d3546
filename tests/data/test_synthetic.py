"""The embedded synthetic splits: deterministic, disjoint, balanced over tags, plausible."""

from __future__ import annotations

from collections import Counter

import numpy as np

from navplan.data.synthetic import SPLITS, TAGS, generate_scene, split_size
from navplan.scoring.planning.baselines import constant_velocity_plan, human_plan
from navplan.scoring.scorer import score


def test_same_index_gives_the_same_scene():
    a, b = generate_scene("synthetic-val", 7), generate_scene("synthetic-val", 7)
    assert a.token == b.token
    assert np.array_equal(a.agent_poses, b.agent_poses) and np.array_equal(a.human_future, b.human_future)


def test_splits_are_disjoint_and_differ():
    tokens = [generate_scene(split, 0).token for split in SPLITS]
    assert len(set(tokens)) == len(tokens)
    a, b = generate_scene("synthetic-train", 3), generate_scene("synthetic-test", 3)
    assert not np.array_equal(a.ego_states, b.ego_states)


def test_every_tag_is_at_least_a_tenth_of_every_split():
    from navplan.data.synthetic import _tag_schedule

    for split, (seed, size) in SPLITS.items():
        counts = Counter(_tag_schedule(seed, size))
        assert set(counts) == set(TAGS)
        assert min(counts.values()) >= 0.1 * size, split


def test_mini_split_scenes_are_valid_and_the_command_matches_the_route():
    for i in range(split_size("synthetic-mini")):
        scene = generate_scene("synthetic-mini", i)
        scene.validate()
        if "intersection_semantic" in scene.tags:
            turn = next(t for t in scene.tags if t.startswith("turn_"))
            assert scene.driving_command == {"turn_left": 0, "turn_straight": 1, "turn_right": 2}[turn]


def test_human_drives_well_and_constant_velocity_does_not():
    human, cv = [], []
    for i in range(18):
        scene = generate_scene("synthetic-mini", i)
        result = score(scene, np.stack([human_plan(scene), constant_velocity_plan(scene)]), "v1")
        human.append(result.PDMS[0])
        cv.append(result.PDMS[1])
    assert np.mean(human) > 0.8
    assert np.mean(cv) < np.mean(human) - 0.2
