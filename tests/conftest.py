"""Shared fixtures: where the reference vectors and the real logs live (read in place)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("NAVPLAN_SHARED", REPO.parent / "shared"))
VECTORS = SHARED / "spec" / "vectors"
# highway-env scenes are generated once and cached; tests share one cache outside the repository
os.environ.setdefault("NAVPLAN_CACHE_DIR", str(Path(tempfile.gettempdir()) / "navplan-test-cache"))


def vector_files() -> list[Path]:
    files = sorted(VECTORS.glob("*.json")) + sorted((VECTORS / "av2").glob("*.json"))
    return [f for f in files if not f.name.endswith(".official.json")]


@pytest.fixture(scope="session")
def vectors_dir() -> Path:
    if not VECTORS.exists():
        pytest.fail(f"reference vectors not found at {VECTORS} (set NAVPLAN_SHARED)")
    return VECTORS
