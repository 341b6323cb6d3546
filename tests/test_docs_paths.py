"""Every repository path the README, docs/ or a docstring names in backticks exists: a moved or deleted
file leaves no pointer behind, and nothing cites a file that does not ship. A path counts as the
repository's when its first part is a top-level entry of the checkout (`scoring/cache.py`,
`docs/experiments.md`, `tests/fixtures/`); upstream file names (NAVSIM's `pdm_scorer.yaml`) and a user's
own paths are not checked."""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP = {
    line.split("/")[0]
    for line in subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
}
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


def docstrings() -> dict[str, str]:
    found = {}
    for folder in CODE_FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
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
