"""The RQ1 permutation-null study: per-seed rows, shared factors told from independent ones."""

from __future__ import annotations

import pytest


def test_null_study_writes_per_seed_rows_and_tells_shared_from_independent(tmp_path):
    import json

    from experiments.rq1_null import run_null_study

    out = tmp_path / "null.json"
    run_null_study(sizes=(150,), shared_counts=(0, 10), dims=20, seeds=2, permutations=49, out=str(out))
    result = json.loads(out.read_text())
    assert len(result["rows"]) == 4 and {e["shared"] for e in result["summary"]} == {0, 10}
    independent, shared = sorted(result["summary"], key=lambda e: e["shared"])
    assert shared["cka"]["p_value"] == pytest.approx(0.02) and independent["cka"]["p_value"] > 0.05
