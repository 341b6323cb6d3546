"""Every Python block of the README runs verbatim from the repository root, as a user pastes it."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from tests.conftest import REPO

BLOCKS = re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)


def test_the_readme_has_its_snippets():
    assert len(BLOCKS) >= 5


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_a_readme_snippet_runs_verbatim(code, tmp_path):
    if "torchrl" in code or "stable_baselines3" in code:
        pytest.importorskip("torchrl", reason="this snippet uses the RL extras")
    script = tmp_path / "snippet.py"
    script.write_text(code)
    (tmp_path / "tests").symlink_to(REPO / "tests")  # a root of its own: results/ from earlier runs are not here
    environment = {**os.environ, "PYTHONPATH": str(REPO)}  # as the README's `.venv/bin/python` from the root
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600, env=environment
    )
    assert done.returncode == 0, done.stderr[-3000:]
