"""The speed-scale sweep: the planner's own score at scale 1, its JSON and plot."""

from __future__ import annotations

import pytest

from tests.conftest import TINY_HEAD


def test_speed_scale_sweep_matches_the_planners_own_score_at_one_and_writes_json_and_plot(tmp_path, capsys):
    import json

    from experiments.speed_scale import main
    from navplan.envs.scene_cache import scene_cache
    from navplan.policies.branches import OBSERVATION
    from navplan.policies.planner import DiffusionPlanner
    from navplan.rl.data import evaluate_planner
    from navplan.rl.imitation import make_planner

    make_planner("fast", "cpu", TINY_HEAD, False).save(tmp_path / "fast")
    out = tmp_path / "sweep.json"
    assert (
        main(
            [
                str(tmp_path / "fast"),
                "--scenes",
                "synthetic-mini",
                "synthetic-val",
                "--scales",
                "0.5,1.0,1.2",
                "--limit",
                "6",
                "--choose-on",
                "synthetic-mini",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    result = json.loads(out.read_text())
    mini, val = result["sweeps"]
    assert (
        [row["scale"] for row in mini["rows"]] == [0.5, 1.0, 1.2]
        and mini["n"] == 6
        and val["scenes"] == "synthetic-val"
    )
    own = evaluate_planner(DiffusionPlanner.load(tmp_path / "fast"), scene_cache("synthetic-mini", OBSERVATION, 6))
    assert mini["rows"][1]["PDMS"] == pytest.approx(own["PDMS"]) and mini["rows"][1]["NC"] == pytest.approx(own["NC"])
    best = max(mini["rows"], key=lambda row: row["PDMS"])
    assert mini["best_scale"] == best["scale"] and mini["gain_at_best"] == pytest.approx(best["PDMS"] - own["PDMS"])
    # the calibration: the scale chosen on mini, measured on val against val's unscaled plans
    (row,) = result["calibrated"]
    on_val = {r["scale"]: r for r in val["rows"]}
    assert row["scenes"] == "synthetic-val" and row["scale"] == mini["best_scale"]
    assert row["gain"] == pytest.approx(on_val[row["scale"]]["PDMS"] - on_val[1.0]["PDMS"])
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "HC" not in mini["rows"][1]
    # --v2: what the slowdown costs in history comfort, the planner's own v2 score at scale 1
    assert (
        main(
            [
                str(tmp_path / "fast"),
                "--scenes",
                "synthetic-mini",
                "--scales",
                "1.0",
                "--limit",
                "6",
                "--v2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    (row,) = json.loads(out.read_text())["sweeps"][0]["rows"]
    own_v2 = evaluate_planner(
        DiffusionPlanner.load(tmp_path / "fast"), scene_cache("synthetic-mini", OBSERVATION, 6), "v2"
    )
    assert row["HC"] == pytest.approx(own_v2["HC"]) and row["EPDMS"] == pytest.approx(own_v2["EPDMS"])
    assert row["PDMS"] == pytest.approx(own["PDMS"])  # the v1 columns stay v1
    assert main([str(tmp_path / "fast"), "--scales", "0.9,fast"]) == 2  # a usage error, named
    assert "--scales must be comma-separated numbers" in capsys.readouterr().err
    assert (
        main([str(tmp_path / "fast"), "--scenes", "synthetic-mini", "--choose-on", "synthetic-val", "--out", str(out)])
        == 1
    )
    assert "choose-on" in capsys.readouterr().err
