"""The README's demo table is what the last full `make demo` wrote (`make demo ARGS=--publish` copies
its summary to docs/demo/ and rewrites the table), and the plots it shows exist (the speed section's
numbers are checked against their bench file by `test_docs_numbers.py`)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from experiments.demo import README_END, README_START, TABLE_COLUMNS
from navplan.data.synthetic import SPLIT_VERSION, split_size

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
    assert summary["test_scenes"] == split_size("synthetic-test"), (
        "synthetic-test changed size since the demo was published"
    )
    assert summary.get("split_version") == SPLIT_VERSION, (
        "the demo was published for another version of the synthetic splits"
    )
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty\.[0-9a-f]{12})?", summary["code"]["commit"] or ""), summary["code"]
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
    from experiments.demo import markdown_table, publish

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


def test_the_demo_times_the_readme_quotes_are_the_published_run():
    summary = json.loads((ROOT / "docs" / "demo" / "summary.json").read_text())
    text = " ".join((ROOT / "README.md").read_text().split())
    wall = round(summary["wall_s"])
    assert f"{wall} s on 2 cores in the last run" in text and f"(~{round(wall / 60)} minutes on 2 cores)" in text
    stages = re.search(r"The last full `make demo` \((\d+) s on 2 cores: (.*?)\), in %:", text)
    assert stages and int(stages.group(1)) == wall
    quoted = [int(s) for s in re.findall(r"(\d+) s\b", stages.group(2))]
    assert quoted == [round(v) for v in summary["stages"].values()], (quoted, summary["stages"])
