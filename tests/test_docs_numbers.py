"""Every number docs/experiments.md (and the README's speed section) quotes comes from a committed
result file: each is followed by a marker naming the file and the key, `81.2<!-- docs/demo/summary.json:
systems.dualdrive.PDMS * 100 -->`, which this test reads back and rounds as quoted. A decimal number
or a percentage without a marker fails, so a finding cannot quote what no file holds (findings whose
files are gone live under "History (not reproduced)", in words)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MARKED = re.compile(
    r"(?P<num>-?\d[\d,]*(?:\.\d+)?)<!-- (?P<file>[^:>]+): (?P<key>[^ >]+)(?: \* (?P<scale>[\d.]+))? -->"
)
UNMARKED = re.compile(r"(?<![\w.\-/])(\d+\.\d+|\d+(?:\.\d+)? ?%)(?![\w.])")
SETTING = re.compile(r"(?P<num>\d[\d,]*)<!-- setting -->")
"""An integer the run was given (a split's size, a step budget), not one it measured."""
MEASURE_UNITS = r"s|seconds?|min|minutes?|h|hours?|ms|scenes?|steps?|epochs?"
UNMARKED_INTEGER = re.compile(rf"(?<![\w.\-/,])(\d[\d,]*) ?({MEASURE_UNITS})\b")
"""An integer with a unit of time or count: a measurement unless marked as a setting."""


def lookup(file: str, key: str):
    """The value at `key` of a JSON file (dotted path) or of a JSON-lines file (`[k=v,...].field`:
    the first line whose fields match)."""
    path = ROOT / file
    assert path.is_file(), f"{file}: the quoted file is not in the repository"
    if file.endswith(".jsonl"):
        selector, _, rest = key.partition("].")
        match = dict(item.split("=", 1) for item in selector.lstrip("[").split(","))
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        found = [r for r in rows if all(str(r.get(k)) == v for k, v in match.items())]
        assert found, f"{file}: no line with {match}"
        value, parts = found[0], rest.split(".")
    else:
        value, parts = json.loads(path.read_text()), key.split(".")
    for part in parts:
        value = value[int(part)] if isinstance(value, list) else value[part]
    return value


def quoted_numbers(text: str) -> list[re.Match]:
    return list(MARKED.finditer(text))


def unmarked_numbers(text: str) -> list[str]:
    text = re.sub(r"```.*?```", " ", text, flags=re.S)  # code blocks: commands and their options
    text = MARKED.sub(" ", text)
    text = re.sub(r"`[^`]*`", " ", text)  # inline code: names, flags, formulas
    text = re.sub(r"\]\([^)]*\)", "]", text)  # link targets
    return UNMARKED.findall(text)


def unmarked_integers(text: str) -> list[str]:
    """Integers with a unit of time or count (seconds, minutes, scenes, steps, epochs) that carry neither a
    file marker nor `<!-- setting -->`: "took 35 minutes" must say which file holds it."""
    text = re.sub(r"```.*?```", " ", text, flags=re.S)
    text = SETTING.sub(" ", MARKED.sub(" ", text))
    text = re.sub(r"`[^`]*`", " ", text)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    return [" ".join(match) for match in UNMARKED_INTEGER.findall(text)]


def _documents() -> dict[str, str]:
    readme = (ROOT / "README.md").read_text()
    speed = readme.split("## Speed", 1)[1].split("\n## ", 1)[0]
    return {"docs/experiments.md": (ROOT / "docs" / "experiments.md").read_text(), "README.md#Speed": speed}


@pytest.mark.parametrize("name", list(_documents()))
def test_every_quoted_number_is_what_its_file_holds(name):
    text = _documents()[name]
    quotes = quoted_numbers(text)
    assert quotes, f"{name} quotes no marked number"
    for quote in quotes:
        value = float(lookup(quote["file"], quote["key"])) * float(quote["scale"] or 1)
        shown = quote["num"].replace(",", "")
        decimals = len(shown.split(".")[1]) if "." in shown else 0
        assert round(value, decimals) == pytest.approx(float(shown), abs=10**-decimals / 2 + 1e-9), quote.group(0)


@pytest.mark.parametrize("name", list(_documents()))
def test_no_decimal_number_or_percentage_goes_unmarked(name):
    assert unmarked_numbers(_documents()[name]) == [], name


@pytest.mark.parametrize("name", list(_documents()))
def test_no_integer_measurement_goes_unmarked(name):
    assert unmarked_integers(_documents()[name]) == [], name


def test_the_integer_check_tells_measurements_from_settings():
    assert unmarked_integers("the bench took 130 minutes on 1,200 scenes") == ["130 minutes", "1,200 scenes"]
    assert unmarked_integers("1,200<!-- setting --> scenes, 92<!-- a.json: wall_min --> minutes, `--steps 50`") == []
    assert unmarked_integers("seeds 0-2, 3 seeds, v1.1, 2026-12-17") == []


def test_the_marker_check_catches_a_wrong_or_unmarked_quote():
    assert unmarked_numbers("PDMS rose by 1.3 points, 40 % of scenes") == ["1.3", "40 %"]
    assert unmarked_numbers("v1.1 and `0.5 s`, 3 seeds, 2026-12-17") == []
    right = round(100 * lookup("docs/demo/summary.json", "systems.dualdrive.PDMS"), 1)
    quote = quoted_numbers(f"{right}<!-- docs/demo/summary.json: systems.dualdrive.PDMS * 100 -->")[0]
    assert round(100 * lookup(quote["file"], quote["key"]), 1) == float(quote["num"])
    wrong = quoted_numbers(f"{right + 1.1:.1f}<!-- docs/demo/summary.json: systems.dualdrive.PDMS * 100 -->")[0]
    assert round(100 * lookup(wrong["file"], wrong["key"]), 1) != float(wrong["num"])


def test_the_readme_quotes_navsims_own_scoring_speed_from_the_reference_vectors():
    """Plans/s of NAVSIM's own scorer: one over each reference scene's median time per candidate."""
    import numpy as np

    files = sorted((ROOT / "tests" / "fixtures" / "vectors").rglob("*.official.json"))
    assert len(files) == 40
    text = " ".join((ROOT / "README.md").read_text().split())
    rates = {}
    for version in ("v1", "v2"):
        seconds = np.array([np.median(json.loads(f.read_text())[version]["timing_s"]["per_candidate"]) for f in files])
        rates[version] = [round(1 / np.median(seconds)), *(round(1 / s) for s in np.percentile(seconds, [90, 10]))]
    (v1, v1_low, v1_high), (v2, v2_low, v2_high) = rates["v1"], rates["v2"]
    quote = (
        f"a median of {v1} (v1) and {v2} (v2) plans/s over the 40 reference scenes "
        f"({v1_low}–{v1_high} and {v2_low}–{v2_high}"
    )
    assert quote in text, (quote, rates)
    plans = sum(len(json.loads(f.read_text())["v1"]["candidates"]) for f in files)
    assert f"20 real Argoverse 2 windows, {plans} plans" in text


def test_the_readme_quotes_the_heads_parameter_counts():
    from navplan.policies.dit import PRESETS, DiTHead

    counted = sum(p.numel() for p in DiTHead(PRESETS["paper"], backbone_dim=1536).parameters())
    assert f"{counted:,} parameters with a 1536-wide VLM projector" in " ".join(
        (ROOT / "README.md").read_text().split()
    )


def test_the_rl_bench_summary_is_what_its_arm_lines_give():
    """The committed re-summary of the RL bench (`--summarise`) agrees with the summary the bench
    itself printed on every field both hold, and with the arm lines it is derived from."""
    from navplan.evaluation.rl_tables import summarise_file

    bench = ROOT / "docs" / "results" / "bench_rl_2026-12-21_split2.jsonl"
    printed = {r["branch"]: r for r in map(json.loads, bench.read_text().splitlines()) if r["bench"] == "rl_summary"}
    committed = [json.loads(line) for line in (bench.parent / (bench.stem + "_summary.jsonl")).read_text().splitlines()]
    assert committed == summarise_file(str(bench))
    assert {r["branch"] for r in committed} == set(printed) == {"fast", "slow"}
    for again in committed:
        first = printed[again["branch"]]
        for key in ("best_rl_arm", "best_control_arm", "seeds", "holds"):
            assert again[key] == first[key]
        for key in ("gain_over_control", "gain_spread", "gain_over_control_eta1", "gain_spread_eta1"):
            assert again[key] == pytest.approx(first[key], abs=1e-12)
        for arm, values in first["arms"].items():
            assert again["arms"][arm]["pdms"] == pytest.approx(values["pdms"], abs=1e-12)
