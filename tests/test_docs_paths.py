"""Every repository path the README, docs/ or a docstring names in backticks exists: a moved or deleted
file leaves no pointer behind, and nothing cites a file that does not ship. A path counts as the
repository's when its first part is a top-level entry of the checkout (`scoring/cache.py`,
`docs/experiments.md`, `tests/fixtures/`); upstream file names (NAVSIM's `pdm_scorer.yaml`) and a user's
own paths are not checked. Nothing cites the team's working files outside the repository, which a user's
clone does not have (the design and style notes, the specs), or an issue number in place of a reason."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CODE_FOLDERS = (
    "core",
    "data",
    "scoring",
    "sources",
    "envs",
    "policies",
    "rl",
    "selection",
    "evaluation",
    "experiments",
)
TOP = {*CODE_FOLDERS, "docs", "tests", "README.md", "Makefile", "pyproject.toml", ".ci"}
"""The checkout's top-level entries (CI tests a copy without `.git`, so not from `git ls-files`)."""
OUTSIDE = "\\.\\./" + "sha" + "red"  # the folder beside the checkout, spelled so this file does not name it
NOTES = "(DES" + "IGN|STY" + "LE)"
SPECS = "sp" + "ec"
UNSHIPPED = re.compile(rf"{OUTSIDE}|(?<![\w/]){NOTES}\.md|(?<![\w/.]){SPECS}/\w+\.md|\b[Ii]ssues? #?\d+(?![\w/])")
"""What a user's clone does not have: the team's design notes and specs, and its issue tracker (an
upstream repository's issue is named with its repository: `autonomousvision/navsim issue #151`)."""
BACKTICKED = re.compile(r"`([^`\s]+)`")
PATHLIKE = re.compile(r"^[\w.\-/]+$")
FILE_SUFFIX = re.compile(r"\.(py|md|json|jsonl|npz|toml|csv|txt|yaml|pkl|gpkg|parquet|feather|sh)$")


def named_paths(text: str) -> list[str]:
    """The backticked tokens of `text` that look like paths: a slash or a file suffix, no glob, no
    placeholder, no dotted module name."""
    found = []
    for token in BACKTICKED.findall(text):
        token = token.rstrip(".,:;")
        if not PATHLIKE.match(token) or ("/" not in token and not FILE_SUFFIX.search(token)):
            continue
        found.append(token)
    return found


def missing(token: str) -> bool:
    """Whether `token` is a repository path that does not exist."""
    return token.split("/")[0] in TOP and not (ROOT / token).exists()


def documents() -> dict[str, str]:
    files = {"README.md": (ROOT / "README.md").read_text()}
    for path in sorted((ROOT / "docs").glob("*.md")):
        files[str(path.relative_to(ROOT))] = path.read_text()
    return files


def fixture_readmes() -> dict[str, str]:
    """The READMEs beside the reference data (their paths are the upstream repositories', not checked)."""
    return {str(p.relative_to(ROOT)): p.read_text() for p in sorted((ROOT / "tests" / "fixtures").rglob("README*.md"))}


def unshipped(text: str) -> list[str]:
    """The citations of `text` a user's clone cannot follow (an upstream issue named with its repository
    is fine)."""
    return [m.group(0) for m in UNSHIPPED.finditer(text) if not re.search(r"[\w-]+/[\w-]+ $", text[: m.start()][-60:])]


def docstrings() -> dict[str, str]:
    found = {}
    for folder in (*CODE_FOLDERS, "tests"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path == Path(__file__).resolve():  # this file names what it looks for
                continue
            tree = ast.parse(path.read_text(), str(path))
            texts = [
                ast.get_docstring(node, clean=False) or ""
                for node in ast.walk(tree)
                if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            ]
            found[str(path.relative_to(ROOT))] = "\n".join(texts)
    return found


@pytest.mark.parametrize("name", list(documents()))
def test_every_path_a_document_names_exists(name):
    assert not [token for token in named_paths(documents()[name]) if missing(token)]


@pytest.mark.parametrize("name", [*documents(), *fixture_readmes()])
def test_no_document_cites_what_does_not_ship(name):
    assert not unshipped({**documents(), **fixture_readmes()}[name])


def test_no_docstring_cites_what_does_not_ship():
    assert not {name: bad for name, text in docstrings().items() if (bad := unshipped(text))}


def test_every_path_a_docstring_names_exists():
    wrong = {
        name: bad
        for name, text in docstrings().items()
        if (bad := [token for token in named_paths(text) if missing(token)])
    }
    assert not wrong


@pytest.mark.parametrize(
    ("text", "flagged"),
    [
        ("the cache (`scoring/cache_old.py`)", ["scoring/cache_old.py"]),
        ("see `docs/nowhere.md`.", ["docs/nowhere.md"]),
        ("`scoring/cache.py` and `docs/layout.md`", []),
        ("a user's `results/run.jsonl`, `metadata/*.csv`, `navsim_ref_scene/1`", []),
    ],
)
def test_a_missing_path_is_caught(text, flagged):
    assert [token for token in named_paths(text) if missing(token)] == flagged


SPEC_FILE, NOTE_FILE, BESIDE = SPECS + "/pdms.md", "DES" + "IGN.md", "../" + "sha" + "red"


@pytest.mark.parametrize(
    ("text", "flagged"),
    [
        (f"as `{SPEC_FILE}` says", [SPEC_FILE]),
        (f"see {NOTE_FILE} and {BESIDE}/paper", [NOTE_FILE, BESIDE]),
        ("fixed in issue 24", ["issue 24"]),
        ("NAVSIM's quirk (autonomousvision/navsim issue #151)", []),
        ("`docs/reference.md`, the issue's own words", []),
    ],
)
def test_an_unshipped_citation_is_caught(text, flagged):
    assert unshipped(text) == flagged


def test_the_layout_map_is_short_and_names_every_room():
    """docs/layout.md stays a map: one row per room, every cell under 200 characters."""
    rows = [line for line in (ROOT / "docs" / "layout.md").read_text().splitlines() if line.startswith("| `")]
    cells = [cell.strip() for row in rows for cell in row.strip("|").split("|")]
    assert max(map(len, cells)) < 200
    named = {row.split("`")[1].rstrip("/") for row in rows}
    assert named >= {"core", "data", "scoring", "sources", "envs", "policies", "selection", "rl", "evaluation"}
