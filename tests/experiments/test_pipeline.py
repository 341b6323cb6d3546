"""`python -m experiments.demo --quick`: the whole pipeline at tiny sizes, writing summary.json, a report, plots."""

from __future__ import annotations

import json
import re

from experiments.demo import main
from navplan.core.fingerprint import code_identity


def test_quick_demo_writes_the_summary_report_and_plots(tmp_path, capsys):
    assert main(["--quick", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert {"human", "constant_velocity", "pdm_closed", "fast", "slow", "hybriddrive", "dualdrive"} <= set(
        summary["systems"]
    )
    for row in summary["systems"].values():
        assert {"NC", "DAC", "DDC", "EP", "TTC", "C", "PDMS", "TLC", "LK", "HC", "EC", "EPDMS"} <= set(row)
        assert 0.0 <= row["PDMS"] <= 1.0 and 0.0 <= row["EPDMS"] <= 1.0
    assert summary["wall_s"] > 0 and {"scenes", "train", "select_evaluate_analyze", "evaluate_selectors"} <= set(
        summary["stages"]
    )
    assert set(summary["jobs_s"]) == {"selection", "evaluate_plain", "analysis"}
    table = json.loads((tmp_path / "selection.json").read_text())
    assert {"fast", "slow", "oracle_best_of_2", "hybriddrive", "dualdrive"} <= {r["method"] for r in table["rows"]}
    assert all({"method", "PDMS", "spread"} <= set(r) for r in table["rows"])
    assert {"fast", "slow"} == set(summary["training"]) and all(0 <= v <= 1 for v in summary["selection"].values())
    assert (tmp_path / "dualdrive.png").stat().st_size > 2000
    assert (tmp_path / "gallery.png").stat().st_size > 2000 and (
        tmp_path / "analysis" / "cka.png"
    ).stat().st_size > 2000
    report = (tmp_path / "report.md").read_text()
    shown = capsys.readouterr()
    assert "| hybriddrive |" in report and "| hybriddrive |" in shown.out
    # the progress line: stage, time, ETA
    assert re.search(r"\[demo quick \d+:\d\d\] stage 2/5 train: .*ETA \d+:\d\d", shown.err)
    assert "stage plots done in" in shown.err and summary["split_version"] >= 1 and summary["code"] == code_identity()
