"""Paired bootstrap intervals and the oracle-gap share (`evaluation.paired`), and the selection
study that applies them to benchmark files (`experiments.selection_ci`)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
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


def _write(folder, name, tokens, scores, valid=None):
    valid = [True] * len(tokens) if valid is None else valid
    pq.write_table(pa.table({"token": tokens, "valid": valid, "PDMS_v1": scores}), folder / f"{name}.parquet")


def test_the_selection_study_pairs_scenes_by_token_and_drops_invalid_ones(tmp_path):
    import json

    from experiments.selection_ci import run_selection_ci

    rng = np.random.default_rng(4)
    tokens = [f"s{i:03d}" for i in range(300)]
    fast, slow = rng.uniform(0.4, 1.0, 300), rng.uniform(0.4, 1.0, 300)
    hybrid = np.maximum(fast, slow) - 0.05
    _write(tmp_path, "fast", tokens, fast)
    _write(tmp_path, "slow", tokens[::-1], slow[::-1])  # another order: pairing is by token
    valid = [i != 7 for i in range(300)]
    _write(tmp_path, "hybrid", tokens, np.where(valid, hybrid, np.nan), valid)
    out = tmp_path / "ci.json"
    result = run_selection_ci(str(tmp_path), "slow", ["hybrid"], ["fast", "slow"], ["fast", "slow"], out=str(out))
    assert result["scenes"] == 299 and json.loads(out.read_text())["scenes"] == 299
    assert result["latency"] == {}  # no sidecars here
    keep = np.array(valid)
    against = result["methods"]["hybrid"]["against"]["slow"]
    assert against["mean"] == pytest.approx(np.mean(hybrid[keep] - slow[keep]))
    assert against["low"] < against["mean"] < against["high"]
    oracle = np.maximum(fast, slow)[keep]
    share = (hybrid[keep].mean() - slow[keep].mean()) / (oracle.mean() - slow[keep].mean())
    assert result["methods"]["hybrid"]["oracle_gap_closed"]["share"] == pytest.approx(share)
    with pytest.raises(FileNotFoundError, match="dual.parquet"):
        run_selection_ci(str(tmp_path), "slow", ["dual"], ["fast", "slow"], ["fast", "slow"], out=str(out))
    with pytest.raises(ValueError, match="--reference"):
        run_selection_ci(str(tmp_path), "pdm", ["hybrid"], ["fast", "slow"], ["fast", "slow"], out=str(out))


def test_the_selection_study_has_no_gap_share_where_a_single_planner_beats_the_oracle(tmp_path):
    """A single planner outside --oracle-of that beats the oracle of the others leaves no gap to
    close: the share is None, the paired differences are still written."""
    from experiments.selection_ci import run_selection_ci

    rng = np.random.default_rng(5)
    tokens = [f"s{i:03d}" for i in range(200)]
    fast, slow = rng.uniform(0.4, 0.6, 200), rng.uniform(0.4, 0.6, 200)
    for name, scores in (("fast", fast), ("slow", slow), ("pdm", np.full(200, 0.9)), ("hybrid", slow + 0.01)):
        _write(tmp_path, name, tokens, scores)
    result = run_selection_ci(
        str(tmp_path), "slow", ["hybrid"], ["fast", "slow", "pdm"], ["fast", "slow"], out=str(tmp_path / "ci.json")
    )
    method = result["methods"]["hybrid"]
    assert result["best_single_on_these_scenes"] == "pdm" and method["oracle_gap_closed_from_best_single"] is None
    assert method["oracle_gap_closed"]["share"] > 0 and method["against"]["pdm"]["mean"] < 0
