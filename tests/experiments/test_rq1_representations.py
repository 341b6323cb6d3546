"""The RQ1 representation study aggregated over seeds."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import TINY_HEAD


def test_the_rq1_study_aggregates_each_seeds_analysis(tmp_path):
    import json

    from experiments.rq1_representations import HEADLINES, run_representations
    from navplan.evaluation.sae import SAEConfig
    from navplan.rl.imitation import make_planner

    for name in ("fast", "slow"):
        make_planner(name, "cpu", TINY_HEAD, False).save(tmp_path / name)
    pairs = [(str(tmp_path / "fast"), str(tmp_path / "slow")), (str(tmp_path / "slow"), str(tmp_path / "fast"))]
    out = tmp_path / "rq1.json"
    result = run_representations(
        pairs, "synthetic-mini", str(out), limit=24, sae=SAEConfig(epochs=2, hidden=16), threads=1
    )
    assert result["seeds"] == 2 and set(result["rows"]) == set(HEADLINES)
    assert {"decision_cka_p_value", "decision_cca_mean@10_null_mean", "backbone_cca_aligned_energy_slow"} <= set(
        HEADLINES
    )
    for name, path in HEADLINES.items():
        per_seed = []
        for i in (0, 1):
            value = json.loads((tmp_path / "rq1" / f"seed{i}" / "analysis.json").read_text())
            for key in path:
                value = value[key]
            per_seed.append(value)
        row = result["rows"][name]
        assert row["per_seed"] == pytest.approx(per_seed) and row["mean"] == pytest.approx(np.mean(per_seed))
        assert row["spread"] == pytest.approx(np.std(per_seed, ddof=1))
    cka = result["rows"]["backbone_cka"]["per_seed"]
    assert cka[0] == pytest.approx(cka[1], abs=1e-6)  # linear CKA is symmetric in the two branches
    assert json.loads(out.read_text())["rows"] == json.loads(json.dumps(result["rows"]))
