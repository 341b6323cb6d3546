"""The metric table is the registry the scorer is built from: each metric's measure is what the per-plan
pass computes, `Scores` holds exactly the table's names, and a metric's role and weight in the table
are what the aggregate applies (changed in the table, the score follows)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from navplan.data.synthetic import generate_scene
from navplan.scoring import Scores, score
from navplan.scoring import metric_table as table
from navplan.scoring.cache import ScoringCache
from navplan.scoring.metrics import MEASURES, plan_metrics
from navplan.scoring.simulation.rollout import simulate_plans

CACHE = ScoringCache(generate_scene("synthetic-mini", 5))
PLANS = np.random.default_rng(3).normal(size=(5, 8, 3)).cumsum(axis=1) * [1.8, 0.4, 0.05]


def test_every_measure_the_table_names_is_registered_and_every_registered_one_is_named():
    named = [m.measure for m in table.METRICS if m.measure is not None]
    assert sorted(named) == sorted(MEASURES) and len(set(named)) == len(named)
    assert [m.name for m in table.METRICS if m.measure is None] == ["EC"]  # two frames, not one rollout


@pytest.mark.parametrize("version", table.VERSIONS)
def test_the_per_plan_pass_computes_the_tables_metrics_of_the_version(version):
    states = simulate_plans(PLANS, CACHE.initial_state, CACHE.scene.timestamp_us)
    out = plan_metrics(states, CACHE.context(version), version)
    assert set(out) == {m.key for m in table.MEASURED[version]} | {"collision_step", "ttc_step"}
    assert all(out[key].shape == (len(PLANS),) for key in out)


def test_scores_has_one_field_per_name_of_the_table():
    names = [f.name for f in dataclasses.fields(Scores)]
    assert names == ["version", *table.ALL_SCORES, "raw_progress", "states", "collision_step"]


@pytest.mark.parametrize("version", table.VERSIONS)
def test_a_version_leaves_the_metrics_it_does_not_define_undefined(version):
    scores = score(CACHE, PLANS, version)
    for name in table.METRIC_NAMES:
        values = getattr(scores, name)
        undefined = name not in table.metric_names(version) or name == "EC"  # EC: no previous frame given
        assert np.isnan(values).all() == undefined and (undefined or not np.isnan(values).any()), name
    assert np.array_equal(scores.reward, getattr(scores, table.AGGREGATE[version]))


@pytest.mark.parametrize("version", table.VERSIONS)
def test_the_headline_score_is_the_tables_formula_computed_by_hand(version):
    """PDMS / EPDMS of real plans against the product of the metrics the table marks as multipliers
    times the mean of the weighted ones with the table's weights, written out here from `METRICS`."""
    scores = score(CACHE, PLANS, version)
    product, numerator, denominator = np.ones(len(PLANS)), np.zeros(len(PLANS)), np.zeros(len(PLANS))
    for metric in table.METRICS:
        values = getattr(scores, metric.name)
        role = metric.roles.get(version)
        if role == table.MULTIPLIER:
            product = product * values
        elif role == table.WEIGHTED and not np.isnan(values).all():
            numerator, denominator = numerator + metric.weights[version] * values, denominator + metric.weights[version]
    np.testing.assert_allclose(getattr(scores, table.AGGREGATE[version]), product * numerator / denominator, atol=1e-12)
    assert len(set(np.round(scores.reward, 6))) > 1  # the plans score differently
