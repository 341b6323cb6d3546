"""Properties every user relies on: scores in range, batch independence, determinism, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score
from tests.conftest import REPO
from tests.scenes import straight_road

SCENE = straight_road(
    [
        ("vehicle", 30.0, 0.0, 0.0, 5.0, 0.0),
        ("vehicle", 10.0, 3.5, 0.0, 12.0, 0.0),
        ("traffic_cone", 60.0, -1.0, 0.0, 0.0, 0.0),
    ]
)
CACHE = ScoringCache(SCENE)

plans_strategy = st.lists(
    st.tuples(st.floats(0.0, 20.0), st.floats(-4.0, 4.0), st.floats(-0.3, 0.3)), min_size=8, max_size=8
).map(lambda rows: np.cumsum(np.array(rows) * [[0.5, 0.25, 0.1]], axis=0))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plans=st.lists(plans_strategy, min_size=1, max_size=4), version=st.sampled_from(["v1", "v2"]))
def test_scores_are_fractions_and_a_plan_scores_the_same_alone_or_in_a_batch(plans, version):
    batch = np.stack(plans)
    together = score(CACHE, batch, version)
    for name in ("NC", "DAC", "DDC", "EP", "TTC"):
        values = getattr(together, name)
        assert np.all((values >= 0) & (values <= 1)), name
    assert np.all((together.reward >= 0) & (together.reward <= 1))
    for i, plan in enumerate(plans):
        alone = score(CACHE, plan[None], version)
        assert alone.reward[0] == together.reward[i]


def scores_json() -> str:
    """Every score of six random plans on a generated scene with traffic, both versions, as exact reprs."""
    from navplan.data.synthetic import generate_scene

    plans = np.random.default_rng(7).normal(size=(6, 8, 3)).cumsum(axis=1) * [2.0, 0.3, 0.05]
    scene = generate_scene("synthetic-mini", 3)
    rows = {v: [score(scene, plans, v).row(i) for i in range(6)] for v in ("v1", "v2")}
    return json.dumps({v: [{k: repr(x) for k, x in row.items()} for row in r] for v, r in rows.items()})


def test_scoring_is_deterministic_across_processes():
    """Two fresh processes (their own compiled-kernel dispatch, hash seeds and thread pools) and this
    one give the same scores to the last bit."""
    command = [
        sys.executable,
        "-c",
        "from tests.scoring.test_scorer_properties import scores_json; print(scores_json())",
    ]
    runs = [
        subprocess.run(
            command, cwd=REPO, capture_output=True, text=True, check=True, env={**os.environ, "PYTHONHASHSEED": seed}
        ).stdout.strip()
        for seed in ("1", "2")
    ]
    assert runs[0] == runs[1] == scores_json()
    assert len({row["PDMS"] for row in json.loads(runs[0])["v1"]}) > 1  # the plans score differently


@pytest.mark.parametrize(
    "plans, message",
    [
        (np.zeros((2, 8)), "shape"),
        (np.full((1, 8, 3), np.nan), "non-finite"),
        (np.full((1, 8, 3), np.inf), "non-finite"),
        ("a plan", "expected"),
    ],
)
def test_malformed_plans_get_a_clear_error(plans, message):
    with pytest.raises(ValueError, match=message):
        score(CACHE, plans, "v1")


def test_unknown_version_is_rejected():
    with pytest.raises(ValueError, match="version"):
        score(CACHE, np.zeros((1, 8, 3)), "v3")
