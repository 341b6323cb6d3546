"""Two-stage (pseudo-simulation) EPDMS: `aggregate_two_stage` against what NAVSIM v2.2's own
`run_pdm_score.main` computed from the same score rows (`tests/fixtures/navsim_two_stage/`), and a
named error wherever NAVSIM's own run fails."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from navplan.scoring.two_stage import TwoStageError, aggregate_two_stage, follow_up_weights
from tests.conftest import TWO_STAGE

CASES = json.loads((TWO_STAGE / "cases.json").read_text())
EXPECTED = json.loads((TWO_STAGE / "expected.json").read_text())
RUNS = list(zip(CASES["runs"], EXPECTED["runs"], strict=True))


def _close(got, want, tolerance: float, where: str) -> None:
    if isinstance(want, dict):
        assert set(got) >= set(want), where
        for key in want:
            _close(got[key], want[key], tolerance, f"{where}.{key}")
    elif isinstance(want, list):
        assert len(got) == len(want), where
        for i, (a, b) in enumerate(zip(got, want, strict=True)):
            _close(a, b, tolerance, f"{where}[{i}]")
    elif want is None:
        assert got is None or math.isnan(got), where
    elif isinstance(want, float):
        assert abs(got - want) <= tolerance, f"{where}: {got} != {want}"
    else:
        assert got == want, where


@pytest.mark.parametrize("run, expected", RUNS, ids=[r["name"] for r, _ in RUNS])
def test_aggregation_matches_navsims_own_run(run, expected):
    assert expected["outcome"] == "ok"
    result = aggregate_two_stage(run["rows"], run["mapping"], run["scene_loader_tokens"])
    _close(result["overall"], expected["overall"], 1e-12, "overall")
    _close(result["groups"], expected["groups"], 1e-12, "groups")
    _close(result["aggregator"], expected["aggregator"], 1e-15, "aggregator")
    _close(result["final_scores"], expected["final_scores"], 1e-15, "final_scores")
    assert result["mapping_used"] == expected["mapping_used"]


def _main():
    return copy.deepcopy(CASES["runs"][0])


def _row(run, token):
    return next(r for r in run["rows"] if r["token"] == token)


def _invalid_row(run):
    row = _row(run, run["mapping"][0][0])
    keep = row["token"]
    row.clear()
    row.update({"token": keep, "valid": False, "weighted_metrics": None, "weighted_metrics_array": None})


def _drop_row(run):
    run["rows"] = [r for r in run["rows"] if r["token"] != run["mapping"][1][2][0][0]]


def _unlisted_row(run):
    extra = copy.deepcopy(run["rows"][0])
    extra["token"] = "0000000000000000"
    run["rows"].append(extra)


def _no_pairs(run):
    run["mapping"][2][2] = []


def _pair_twice(run):
    run["mapping"][3][2].append(list(run["mapping"][4][2][0]))


def _frames_far_apart(run):
    _row(run, run["mapping"][0][0])["start_time"] += 1.0


def _nothing_loaded(run):
    run["scene_loader_tokens"] = ["ffffffffffffffff"]


FAILURES = [  # what NAVSIM's own run raises on such rows (README of the fixtures)
    ("an invalid row in a group", _invalid_row, "Invalid interval nan"),
    ("a follow-up without a row", _drop_row, "no score row"),
    ("a scored row no group lists", _unlisted_row, "in no group"),
    ("a group without follow-ups", _no_pairs, "ZeroDivisionError"),
    ("a pair listed by two groups", _pair_twice, "duplicate labels"),
    ("frames 1.5 s apart", _frames_far_apart, "0 < dt < 0.55"),
    ("no group loaded", _nothing_loaded, "nothing to concatenate"),
]


@pytest.mark.parametrize("case", FAILURES, ids=[c[0] for c in FAILURES])
def test_where_navsims_run_fails_the_error_says_why(case):
    _, mutate, message = case
    run = _main()
    mutate(run)
    with pytest.raises(TwoStageError, match=message):
        aggregate_two_stage(run["rows"], run["mapping"], run.get("scene_loader_tokens"))


def test_a_nan_start_point_leaves_its_group_out_of_the_means_as_navsim_does():
    run = _main()
    group = run["mapping"][0]
    _row(run, group[2][0][0])["start_point_x"] = None  # its weight stays NaN: the group's value is NaN
    result = aggregate_two_stage(run["rows"], run["mapping"])
    assert math.isnan(result["groups"][0]["combined"]["score"])
    others = [g["combined"]["score"] for g in result["groups"][1:]]
    assert result["overall"]["extended_pdm_score_combined"] == pytest.approx(np.mean(others), abs=1e-15)


def test_follow_up_weights_are_navsims_kernel():
    near = follow_up_weights([10.0, 0.0], [[10.0, 0.1], [13.0, 0.0]])
    assert near[0] > 0.99 and abs(near.sum() - 1.0) < 1e-15
    far = follow_up_weights([0.0, 0.0], [[50.0, 0.0], [0.0, 60.0], [70.0, 70.0]])
    np.testing.assert_array_equal(far, np.full(3, 1.0 / 3.0))  # every weight vanishes: uniform
    assert follow_up_weights([0.0, 0.0], [[0.3, 0.0]])[0] == 1.0  # a single pair always weighs 1
