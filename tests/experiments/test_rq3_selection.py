"""The RQ3 selection study: its table, reuse of finished seeds, control folders."""

from __future__ import annotations

import pytest
import torch

from tests.conftest import TINY_HEAD

torch.set_num_threads(1)


def test_selection_experiment_writes_the_table(tmp_path):
    import json

    from experiments.rq3_selection import ScorerDesign, run_selection
    from navplan.rl.imitation import make_planner

    small = TINY_HEAD
    for name in ("fast", "slow"):
        make_planner(name, "cpu", small, False).save(tmp_path / name)
    make_planner("fast", "cpu", small, False, backbone="vit").save(tmp_path / "vit")
    result = run_selection(
        str(tmp_path / "fast"),
        str(tmp_path / "slow"),
        out=str(tmp_path / "selection.json"),
        train_limit=16,
        eval_limit=16,
        scorer_epochs=1,
        threads=1,
        controls={"vit": str(tmp_path / "vit")},
        design=ScorerDesign("synthetic-rl", "constant_acceleration", 0.5),  # the demo runs the default one
    )
    assert result["scorer_design"] == {
        "train_scenes": "synthetic-rl",
        "forecast_model": "constant_acceleration",
        "pairwise_weight": 0.5,
    }
    assert result["scorer_config"]["forecast_model"] == "constant_acceleration"
    assert set(result["candidates"]["ranking_auc"]) >= {"all_pairs", "decisive_pairs"}
    rows = {r["method"]: r for r in json.loads((tmp_path / "selection.json").read_text())["rows"]}
    assert {"fast", "slow", "control_vit", "oracle_best_of_2", "hybriddrive", "dualdrive"} <= set(rows)
    paired = result["paired"]  # each wrapper against the val-chosen single planner, paired over the test scenes
    assert paired["val_best_single"] in ("fast", "slow", "control_vit") and result["controls"] == {
        "vit": str(tmp_path / "vit")
    }
    reference = rows[paired["val_best_single"]]["PDMS"]
    for method in ("hybriddrive", "dualdrive"):
        against = paired["methods"][method]["against_val_best_single"]
        assert against["mean"] == pytest.approx(rows[method]["PDMS"] - reference)
        assert against["low"] <= against["mean"] <= against["high"] and against["scenes"] == 16
        for single in ("fast", "slow", "control_vit"):  # and against every single planner, the control included
            difference = paired["methods"][method]["against_single"][single]["mean"]
            assert difference == pytest.approx(rows[method]["PDMS"] - rows[single]["PDMS"])
    assert rows["oracle_best_of_2"]["PDMS"] >= max(rows["fast"]["PDMS"], rows["slow"]["PDMS"]) - 1e-12
    selectors = (
        "fast",
        "slow",
        "trajectory_mean",
        "rule_based",
        "forecast_rule",
        "adaptive_alpha",
        "scorer_endpoints_only",
        "hybriddrive",
        "dualdrive",
    )
    # the oracle bounds every selector
    assert rows["oracle_best_of_11"]["PDMS"] >= max(rows[m]["PDMS"] for m in selectors) - 1e-12
    for branch in ("fast", "slow"):
        assert (
            rows[branch]["PDMS"]
            <= rows[f"{branch}_best_of_3"]["PDMS"] + 1e-12
            <= rows[f"{branch}_best_of_6"]["PDMS"] + 2e-12
        )
    # gamma is fitted on val
    assert (
        rows["dualdrive"]["val_slow_share"] <= 0.3
        and 0 <= rows["dualdrive"]["slow_share"] <= 1
        and result["scenes"] == 16
    )
    assert result["split_sizes"] == {"train": 16, "val": 16, "test": 16}
    assert (
        set(result["tail_risk"]["hybriddrive"]) == {"0.2", "0.5"}
        and result["latency_ms"]["hybrid"] > result["latency_ms"]["fast"]
    )
    sweep = result["dualdrive_sweep"]
    assert sweep[0]["fast_share"] == 1.0 and sweep[-1]["fast_share"] == 0.0


def test_a_study_reuses_a_finished_seed_only_at_the_same_scenes(tmp_path, monkeypatch):
    """A seed measured on other scenes (a split that grew, another limit) is measured again, not
    averaged into the new table."""
    import dataclasses
    import json

    import experiments.rq3_selection as experiment
    from navplan.selection.scorer import ScorerConfig

    rerun = []
    monkeypatch.setattr(experiment, "run_selection", lambda *args, **kwargs: rerun.append(args[3]) or {"seed": args[3]})
    monkeypatch.setattr(experiment, "aggregate_selection", lambda results: {"seeds": [r["seed"] for r in results]})
    finished = {
        "seed": 0,
        "fast_dir": "F",
        "slow_dir": "S",
        "scorer_config": dataclasses.asdict(ScorerConfig()),
        "table_version": experiment.TABLE_VERSION,
        "split_sizes": experiment.split_sizes(None, 8),
    }
    (tmp_path / "selection_seed0.json").write_text(json.dumps(finished))
    experiment.run_study([("F", "S")], out=str(tmp_path / "selection.json"), eval_limit=8)
    assert rerun == [] and experiment.split_sizes(None, 8)["test"] == 8
    experiment.run_study([("F", "S")], out=str(tmp_path / "selection.json"), eval_limit=4)
    assert rerun == [0]
    experiment.run_study([("F", "S")], out=str(tmp_path / "selection.json"), eval_limit=8, controls=[{"vit": "V"}])
    assert rerun == [0, 0]  # a seed measured without a control asked for now is measured again
    experiment.run_study([("F", "S2")], out=str(tmp_path / "selection.json"), eval_limit=8)
    assert rerun == [0, 0, 0]  # and one of another slow branch
    design = experiment.ScorerDesign(pairwise_weight=1.0)
    experiment.run_study([("F", "S")], out=str(tmp_path / "selection.json"), eval_limit=8, design=design)
    assert rerun == [0, 0, 0, 0]  # and one whose scorer is made another way


def test_control_folders_fill_each_seed_and_refuse_what_is_not_there(tmp_path):
    from experiments.rq3_selection import control_folders
    from navplan.core.object_spec import SpecError

    for seed in range(2):
        (tmp_path / f"seed{seed}").mkdir()
    template = f"vit={tmp_path}/seed{{seed}}"
    assert control_folders([template], 2) == [{"vit": f"{tmp_path}/seed0"}, {"vit": f"{tmp_path}/seed1"}]
    with pytest.raises(SpecError, match="seed2"):
        control_folders([template], 3)
    with pytest.raises(SpecError, match="given twice"):
        control_folders([template, template], 2)
