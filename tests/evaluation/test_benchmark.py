"""The benchmark runner: rows, invalid scenes, tables, and an exact resume after SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from navplan.evaluation.benchmark import evaluate, markdown_summary, summary
from navplan.policies.base import Policy

REPO = Path(__file__).resolve().parents[2]


def test_rows_hold_every_subscore_and_the_tables_follow(tmp_path):
    table = evaluate("constant_velocity", "synthetic-mini", tmp_path / "cv.parquet", limit=6, progress=False)
    assert table.num_rows == 6 and all(table.column("valid").to_pylist())
    for column in ("NC_v1", "PDMS_v1", "EPDMS_v2", "LK_v2", "EC_v2", "latency_ms", "tags"):
        assert column in table.column_names
    pdms = table.column("PDMS_v1").to_numpy()
    assert np.all((pdms >= 0) & (pdms <= 1))
    result = summary(table)
    assert result["all"]["scenes"] == 6 and abs(result["all"]["PDMS_v1"] - pdms.mean()) < 1e-12
    assert "| all | 6 |" in markdown_summary(result)
    assert not (tmp_path / "cv.parquet.parts").exists()


def test_ec_comes_from_planning_on_the_previous_frame(tmp_path):
    from tests.conftest import AV2_LOGS as LOGS

    table = evaluate("human", str(LOGS), tmp_path / "h.parquet", progress=False)
    ec = table.column("EC_v2").to_numpy()
    assert np.isfinite(ec).sum() >= table.num_rows - 2  # only each log's first window lacks its predecessor
    assert np.all(np.isnan(ec) | ((ec >= 0) & (ec <= 1)))


class Exploding(Policy):
    name = "exploding"

    def plan(self, obs_batch, scenes=None):
        raise RuntimeError("boom")


def test_a_failing_scene_is_recorded_and_the_run_goes_on(tmp_path):
    table = evaluate(Exploding(), "synthetic-mini", tmp_path / "x.parquet", limit=3, progress=False)
    assert table.num_rows == 3 and not any(table.column("valid").to_pylist())
    assert table.column("error").to_pylist()[0].endswith("plan() raised RuntimeError: boom")
    assert summary(table)["invalid"] == 3


def test_a_benchmark_killed_with_sigkill_resumes_to_an_identical_parquet(tmp_path):
    args = [
        sys.executable,
        "-m",
        "navplan.evaluation.cli",
        "benchmark",
        "--policy",
        "constant_velocity",
        "--scenes",
        "synthetic-val",
        "--limit",
        "128",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    subprocess.run(
        args + ["--out", str(tmp_path / "straight.parquet")], cwd=REPO, env=env, check=True, capture_output=True
    )
    killed = tmp_path / "killed.parquet"
    process = subprocess.Popen(
        args + ["--out", str(killed)], cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    parts = tmp_path / "killed.parquet.parts"
    deadline = time.time() + 300
    while time.time() < deadline and len(list(parts.glob("part-*[0-9].parquet"))) < 2:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not killed.exists() and 1 <= len(list(parts.glob("part-*[0-9].parquet"))) < 4
    subprocess.run(args + ["--out", str(killed)], cwd=REPO, env=env, check=True, capture_output=True)
    # byte for byte (NaN != NaN in Table.equals)
    assert killed.read_bytes() == (tmp_path / "straight.parquet").read_bytes()


def test_a_resumed_benchmark_skips_finished_chunks_and_leaves_no_part_folders(tmp_path, monkeypatch):
    from navplan.evaluation import benchmark

    out = tmp_path / "run.parquet"
    original = benchmark.write_part
    computed = []

    def interrupted(policy, cache, indices, part, key, batch_size, *more):
        if computed:
            raise KeyboardInterrupt  # killed during the second chunk
        computed.append(indices[0])
        return original(policy, cache, indices, part, key, batch_size, *more)

    monkeypatch.setattr(benchmark, "write_part", interrupted)
    with pytest.raises(KeyboardInterrupt):
        evaluate("constant_velocity", "synthetic-mini", out, limit=36, progress=False)
    assert computed == [0] and (tmp_path / "run.parquet.parts" / "part-00000.parquet").exists()
    computed.clear()
    monkeypatch.setattr(
        benchmark,
        "write_part",
        lambda policy, cache, indices, part, key, batch_size, *more: (
            computed.append(indices[0]) or original(policy, cache, indices, part, key, batch_size, *more)
        ),
    )
    table = evaluate("constant_velocity", "synthetic-mini", out, limit=36, progress=False)
    assert computed == [benchmark.CHUNK] and table.num_rows == 36  # the finished first chunk was kept
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "run.csv",
        "run.json",
        "run.latency.parquet",
        "run.md",
        "run.parquet",
        "run.parquet.lock",
    ]
