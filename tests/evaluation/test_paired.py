"""Paired bootstrap intervals and the oracle-gap share (`evaluation.paired`), and the selection
study that applies them to benchmark files (`experiments.selection_ci`)."""

from __future__ import annotations

import numpy as np
import pytest

from navplan.evaluation.paired import gap_closed, paired_bootstrap


def test_the_interval_covers_a_planted_gain_at_the_width_sampling_theory_gives():
    rng = np.random.default_rng(0)
    n = 2000
    scene = rng.uniform(0.2, 1.0, n)  # the scene-to-scene spread both planners share
    b = scene
    a = scene + 0.02 + 0.05 * rng.normal(size=n)
    result = paired_bootstrap(a, b, resamples=4000, seed=1)
    assert result.low < 0.02 < result.high and result.mean == pytest.approx(np.mean(a - b))
    theory = 2 * 1.96 * np.std(a - b) / np.sqrt(n)  # a sampling tolerance: the bootstrap's own noise
    assert result.high - result.low == pytest.approx(theory, rel=0.1)
    assert result.p_not_above < 0.001 and result.scenes == n
    # unpaired, the shared spread would swamp the gain: the paired interval is far narrower
    assert result.high - result.low < 0.2 * 2 * 1.96 * np.std(a) * np.sqrt(2 / n)
    assert paired_bootstrap(a, b, resamples=4000, seed=1) == result  # deterministic under the seed


def test_no_difference_gives_a_centred_interval_and_bad_input_is_refused():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=500), rng.normal(size=500)
    result = paired_bootstrap(a, a.copy())
    assert result.mean == result.low == result.high == 0.0 and result.p_not_above == 1.0
    assert 0.05 < paired_bootstrap(a, b - b.mean() + a.mean(), resamples=2000).p_not_above < 0.95
    with pytest.raises(ValueError, match="same scenes"):
        paired_bootstrap(a, b[:-1])
    with pytest.raises(ValueError, match="finite"):
        paired_bootstrap(np.r_[a[:-1], np.nan], b)


def test_gap_closed_is_the_share_of_the_oracles_gain():
    rng = np.random.default_rng(3)
    reference = rng.uniform(0.3, 0.9, 400)
    oracle = np.minimum(reference + rng.uniform(0.0, 0.2, 400), 1.0)
    half = reference + 0.5 * (oracle - reference)
    result = gap_closed(half, reference, oracle, resamples=1000)
    assert result["share"] == pytest.approx(0.5) and result["low"] == pytest.approx(0.5)
    assert result["high"] == pytest.approx(0.5)
    noisy = gap_closed(half + rng.normal(0, 0.05, 400), reference, oracle, resamples=1000)
    assert noisy["low"] < noisy["share"] < noisy["high"]
    with pytest.raises(ValueError, match="no gap"):
        gap_closed(half, oracle, reference)
