"""The selection study over benchmark files: scenes paired by token, invalid ones dropped, the oracle-gap share."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest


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
