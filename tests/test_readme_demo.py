"""The README's demo table is what the last full `make demo` wrote (`navplan demo --publish` copies
its summary to docs/demo/ and rewrites the table), and the plots it shows exist."""

from __future__ import annotations

import json
import re
from pathlib import Path

from navplan.envs.data.synthetic import SPLIT_VERSION, split_size
from navplan.evaluation.pipeline import README_END, README_START, TABLE_COLUMNS

ROOT = Path(__file__).resolve().parents[1]


def _readme_table() -> dict[str, list[float]]:
    text = (ROOT / "README.md").read_text()
    block = text.split(README_START, 1)[1].split(README_END, 1)[0]
    rows = {}
    for line in block.strip().splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0]] = [float(c) for c in cells[1:]]
    return rows


def test_readme_table_matches_the_published_demo_summary():
    summary = json.loads((ROOT / "docs" / "demo" / "summary.json").read_text())
    assert not summary["quick"], "the README must show a full-size demo, not --quick"
    assert summary["test_scenes"] == split_size("synthetic-test"), "synthetic-test changed size since the demo was published"
    assert summary.get("split_version") == SPLIT_VERSION, "the demo was published for another version of the synthetic splits"
    assert summary["code"]["navplan"] and "commit" in summary["code"]
    table = _readme_table()
    assert list(table) == list(summary["systems"])
    for system, values in table.items():
        expected = [round(100 * summary["systems"][system][c], 1) for c in TABLE_COLUMNS]
        assert values == expected, system


def test_readme_shows_two_demo_plots_that_exist():
    text = (ROOT / "README.md").read_text()
    shown = re.findall(r"!\[[^\]]*\]\((docs/demo/[^)]+\.png)\)", text)
    assert len(set(shown)) >= 2
    for path in shown:
        assert (ROOT / path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_publish_rewrites_only_the_table_block(tmp_path):
    from navplan.evaluation.pipeline import markdown_table, publish

    results = tmp_path / "results"
    results.mkdir()
    report = {"systems": {"human": {c: 0.5 for c in TABLE_COLUMNS}}, "quick": False}
    (results / "summary.json").write_text(json.dumps(report))
    for name in ("gallery.png", "dualdrive.png"):
        (results / name).write_bytes(b"\x89PNG\r\n\x1a\nfake")
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{README_START}\nold table\n{README_END}\noutro\n")
    publish(results, readme, tmp_path / "docs")
    assert readme.read_text() == f"intro\n{README_START}\n{markdown_table(report)}\n{README_END}\noutro\n"
    assert (tmp_path / "docs" / "dualdrive.png").exists()
