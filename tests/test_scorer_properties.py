"""Properties every user relies on: scores in range, batch independence, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from navplan.envs.scoring.cache import ScoringCache
from navplan.envs.scoring.scorer import score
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


def test_scoring_is_deterministic():
    plan = np.column_stack([np.arange(1, 9) * 5.0, np.linspace(0, 1, 8), np.zeros(8)])
    first = score(straight_road(), plan, "v2").row(0)
    second = score(straight_road(), plan, "v2").row(0)
    assert first == second or all(
        a == b or (np.isnan(a) and np.isnan(b)) for a, b in zip(first.values(), second.values(), strict=False)
    )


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
