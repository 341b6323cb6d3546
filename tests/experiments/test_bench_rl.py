"""`make bench-rl`: its stages, a failed run, re-summarising a finished output, the arm rows."""

from __future__ import annotations

import json

import pytest

from navplan.envs.scene_cache import scene_cache
from navplan.policies.branches import OBSERVATION


def test_bench_rl_resummarises_a_finished_output_from_its_arm_lines(tmp_path, capsys):

    from experiments.bench_rl import BenchArgs, bench
    from navplan.evaluation.rl_tables import summarise_arms

    rows = [
        {"bench": "rl_arm", "branch": b, "seed": s, "arm": a, "val_pdms": v, "pdms": v + 0.01 * s, "pdms_eta1": v}
        for b in ("fast", "slow")
        for s in range(3)
        for a, v in (("recogdrive", 0.8), ("control_speed_scale", 0.7))
    ]
    path = tmp_path / "bench.jsonl"
    path.write_text("noise from a library\n" + "\n".join(json.dumps(r) for r in rows) + "\n")
    assert bench(BenchArgs(summarise=str(path))) == 0
    printed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert printed == [summarise_arms(b, [r for r in rows if r["branch"] == b]) for b in ("fast", "slow")]
    assert printed[0]["gain_over_control"] == pytest.approx(0.1)
    path.write_text('{"bench": "rl", "branch": "fast"}\n')
    with pytest.raises(ValueError, match="bench.jsonl: holds no rl_arm lines"):
        bench(BenchArgs(summarise=str(path)))


def test_bench_rl_says_a_failed_run_at_once_keeps_the_others_and_writes_no_summary(monkeypatch, capsys):
    """A run that fails is reported when it fails, its later stages are not started, the other
    runs' rows still come out, and the bench then refuses to summarise a partial set of runs."""
    from concurrent.futures import ThreadPoolExecutor

    import experiments.bench_rl as bench_rl

    started = []

    def job(args, stores, branch, seed, stage, inputs):
        started.append((branch, seed, stage))
        if (branch, seed, stage) == ("slow", 1, "il"):
            raise ValueError("slow seed 1 broke")
        if stage == "il":
            return {"rows": []}
        return {"rows": [{"bench": "rl_arm", "branch": branch, "seed": seed, "arm": stage, "val_pdms": 0.8}]}

    monkeypatch.setattr(bench_rl, "scene_stores", lambda args: {})
    monkeypatch.setattr(bench_rl, "_job", job)
    monkeypatch.setattr(bench_rl, "process_pool", lambda workers: ThreadPoolExecutor(1))
    with pytest.raises(RuntimeError, match=r"1 of 4 runs failed: \[\('slow', 1\)\]"):
        bench_rl.bench(bench_rl.BenchArgs(seeds=(0, 1), recipes=("recogdrive",), controls=False))
    out, err = capsys.readouterr()
    assert "the slow seed 1 run failed (il)" in err and "slow seed 1 broke" in err
    lines = [json.loads(line) for line in out.strip().splitlines()]
    assert lines[0]["bench"] == "rl_run" and lines[0]["seeds"] == [0, 1] and "commit" in lines[0]["code"]
    assert len(lines) == 4 and "rl_summary" not in out  # rl_run and the 3 other runs' recogdrive rows
    assert ("slow", 1, "recogdrive") not in started and len(started) == 7  # the failed run's RL never started


def test_bench_rl_starts_a_stage_once_its_inputs_are_done_slow_runs_and_later_stages_first(monkeypatch, capsys):
    """Stages run as their inputs finish: every RL recipe after its run's IL, the more-IL control
    after both recipes with their wall times; one free worker takes the slow runs' stages and a
    run's later stages first, so no worker idles while a long chain waits."""
    from concurrent.futures import ThreadPoolExecutor

    import experiments.bench_rl as bench_rl

    order = []

    def job(args, stores, branch, seed, stage, inputs):
        order.append((branch, seed, stage))
        assert set(inputs) == set(bench_rl.depends_on(args, stage))
        if stage == "more_il":
            assert [inputs[r]["rl_wall_s"] for r in args.recipes] == [1.0, 2.0]
        return {"rows": [], "rl_wall_s": {"recogdrive": 1.0, "evaluated-plan": 2.0}.get(stage)}

    monkeypatch.setattr(bench_rl, "scene_stores", lambda args: {})
    monkeypatch.setattr(bench_rl, "_job", job)
    monkeypatch.setattr(bench_rl, "plot_val_curves", lambda out: "plot.png")
    monkeypatch.setattr(bench_rl, "summarise_arms", lambda branch, rows: {"bench": "rl_summary"})
    monkeypatch.setattr(bench_rl, "process_pool", lambda workers: ThreadPoolExecutor(1))
    assert bench_rl.bench(bench_rl.BenchArgs(seeds=(0, 1), workers=1)) == 0
    stages = ["il", "evaluated-plan", "recogdrive", "more_il"]  # the later recipe first: one rule
    assert order == [("slow", 0, "il"), *[("slow", 0, s) for s in stages[1:]], ("slow", 1, "il")] + [
        *[("slow", 1, s) for s in stages[1:]],
        *[("fast", seed, s) for seed in (0, 1) for s in stages],
    ]
    schedule = json.loads(capsys.readouterr().out.strip().splitlines()[-1])  # where the bench's time went
    assert schedule["bench"] == "rl_schedule" and schedule["wall_s"] >= schedule["stores_s"] >= 0
    spans = {(r["branch"], r["seed"], r["stage"]): (r["start_s"], r["end_s"]) for r in schedule["stages"]}
    assert set(spans) == set(order) and all(start <= end for start, end in spans.values())
    assert spans[("slow", 0, "more_il")][0] >= spans[("slow", 0, "recogdrive")][1]


def test_bench_rl_arm_rows_carry_every_sub_score_from_the_plans_test_scores_reads(il_planner):
    """An arm's row holds v1 and v2 sub-scores (DDC and TLC included) as fractions, from the same
    plans `test_scores` scores; the speed-scale control's scale is on its grid and chosen on val."""
    import experiments.bench_rl as bench_rl
    from navplan.policies.planner import DiffusionPlanner

    planner = DiffusionPlanner.load(il_planner)
    test, val = scene_cache("synthetic-mini", OBSERVATION, 4), scene_cache("synthetic-mini", OBSERVATION, 3)
    row = bench_rl.arm_row("fast", 0, "il", planner, test, val, 1.0)
    keys = ("pdms", "pdms_eta1", "epdms", "val_pdms", "nc", "dac", "ttc", "ep", "c", "lk", "hc", "ddc", "tlc")
    assert all(0.0 <= row[key] <= 1.0 for key in keys), row
    assert row["pdms"] == bench_rl.test_scores(planner, test)["pdms"]
    control = bench_rl.speed_scale_row("fast", 0, planner, test, val)
    assert control["scale"] in bench_rl.SCALE_GRID and control["arm"] == "control_speed_scale"


def test_the_more_il_budget_is_the_rl_arms_labelled_plans_whatever_the_wall_time():
    import experiments.bench_rl as bench_rl

    args = bench_rl.BenchArgs(recipes=("recogdrive", "evaluated-plan"))
    most = max(args.labelled_plans(r) for r in args.recipes)
    assert most == 150 * 16 * 16  # evaluated-plan: 150 steps of 16 scenes x 16 plans
    assert bench_rl.more_il_steps(args, 32) == most // 32
    assert bench_rl.more_il_steps(bench_rl.BenchArgs(recipes=()), 32) == 1
    assert bench_rl.MORE_IL_EVAL_EVERY == 50


def test_every_rl_recipe_trains_on_scenes_no_il_run_imitates():
    from navplan.rl.imitation import ILConfig
    from navplan.rl.refine import RECIPES

    assert {recipe.get("scenes") for recipe in RECIPES.values()} == {"synthetic-rl"}
    assert ILConfig().scenes != "synthetic-rl"
