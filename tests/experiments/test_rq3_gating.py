"""The RQ3 gating table: every row bounded by the oracle."""

from __future__ import annotations

import torch

from tests.conftest import TINY_HEAD

torch.set_num_threads(1)


def test_gating_table_rows_are_bounded_by_the_oracle(tmp_path):
    import json

    import torch

    from experiments.rq3_gating import run_gating
    from navplan.evaluation.sae import SAEConfig
    from navplan.rl.imitation import make_planner

    torch.manual_seed(0)  # the planners' initial weights: the same table every run
    for name in ("fast", "slow"):
        make_planner(name, "cpu", TINY_HEAD, False).save(tmp_path / name)
    result = run_gating(
        str(tmp_path / "fast"),
        str(tmp_path / "slow"),
        str(tmp_path / "gating.json"),
        train_limit=40,
        eval_limit=16,
        sae=SAEConfig(epochs=3, hidden=16),
        threads=1,
    )
    rows = {r["method"]: r["PDMS"] for r in json.loads((tmp_path / "gating.json").read_text())["rows"]}
    rules = {
        "rule_more_unique_wins",
        "rule_shared_dominant",
        "rule_smoothed_shared_dominance",
        "rule_fast_prior_fallback",
    }
    assert rules <= set(rows) and result["scenes"] == 16
    for method, value in rows.items():  # a gate picks one of the two plans per scene: never above best-of-two
        assert 0.0 <= value <= rows["oracle_best_of_2"] + 1e-12, method
    assert {r["tau"] for r in result["tau_sweeps"]["rule_shared_dominant"]} == {0.5, 0.6, 0.7, 0.8, 0.9}
