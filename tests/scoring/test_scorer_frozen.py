"""The compiled scorer against the scores the previous (numpy and shapely) scorer gave on 240
synthetic-val scenes x 64 plans: binary and ternary sub-scores identical, EP, PDMS and EPDMS
within 1e-6 (the frozen file keeps them in float32)."""

from __future__ import annotations

import numpy as np

from tests.frozen.scorer_frozen import CONTINUOUS, load_frozen, score_table


def test_scorer_matches_the_frozen_scores_of_the_previous_scorer():
    frozen = load_frozen()
    current = score_table()
    assert sorted(current) == sorted(frozen)
    for key, expected in frozen.items():
        got = current[key]
        assert got.shape == expected.shape, key
        if key.split("_", 1)[1] in CONTINUOUS:
            worst = np.max(np.abs(got - expected))
            assert worst <= 1e-6, f"{key}: differs by up to {worst:.3g}"
        else:
            differ = np.argwhere(got != expected)
            assert len(differ) == 0, f"{key}: {len(differ)} plans differ, first (scene, plan) {tuple(differ[0])}"


def test_a_plans_scores_do_not_depend_on_its_batch_across_the_64_plan_passes():
    from navplan.scoring.cache import ScoringCache
    from navplan.scoring.scorer import ALL_SCORES, score
    from tests.frozen.scorer_frozen import frozen_plans
    from tests.frozen.synthetic_v1 import generate_scene

    scene = generate_scene("synthetic-val", 5)
    cache = ScoringCache(scene)
    plans = np.concatenate([frozen_plans(scene, 5), frozen_plans(scene, 6), frozen_plans(scene, 7)[:22]])  # 150
    for version in ("v1", "v2"):
        batch = score(cache, plans, version)
        for start, stop in ((0, 1), (63, 65), (127, 150)):  # across and after the passes' edges
            part = score(cache, plans[start:stop], version)
            for name in ALL_SCORES:
                np.testing.assert_array_equal(getattr(part, name), getattr(batch, name)[start:stop], err_msg=name)
