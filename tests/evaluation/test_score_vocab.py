"""Vocabulary scoring: N fixed trajectories scored on every scene, every sub-score of every version,
written in chunks that resume, refuse another run's work, and decode to the scorer's own numbers."""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from navplan.core.fingerprint import FingerprintMismatch
from navplan.evaluation.score_vocab import read_vocab_scores, score_vocab
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score
from navplan.scoring.vocabulary import check_vocabulary, score_vocabulary
from navplan.sources.catalog import open_source
from tests.conftest import METRIC_CACHES, REPO


def _vocab(n: int = 96, seed: int = 0) -> np.ndarray:
    """Straight-ish trajectories at 0 ... 15 m/s with some lateral spread and curvature."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, 9) * 0.5
    speed = rng.uniform(0.0, 15.0, (n, 1))
    lateral = rng.normal(0.0, 1.5, (n, 1)) * (t / 4.0) ** 2
    plans = np.zeros((n, 8, 3))
    plans[..., 0] = speed * t
    plans[..., 1] = lateral
    plans[..., 2] = np.arctan2(np.gradient(lateral, axis=1), np.maximum(np.gradient(plans[..., 0], axis=1), 1e-3))
    return plans


def test_each_entry_scores_as_score_scores_it_alone():
    vocab = _vocab(300)
    for scene in (open_source("synthetic-mini").scene(2), open_source(METRIC_CACHES / "v2").scene(7)):
        cache = ScoringCache(scene)
        out = score_vocabulary(cache, vocab, batch=128)
        assert tuple(out) == cache.versions
        for version, arrays in out.items():
            previous = vocab if version == "v2" and cache.previous_state is not None else None
            reference = score(cache, vocab, version, previous_plans=previous)
            for name, values in arrays.items():
                np.testing.assert_array_equal(values, getattr(reference, name), err_msg=f"{version} {name}")


def test_a_vocabulary_of_forty_poses_at_ten_hertz_is_the_same_plan_as_eight_at_two():
    """NAVSIM interpolates a plan linearly: the 40 poses at 0.1 s of a linear-in-time plan are that plan."""
    t8, t40 = np.arange(1, 9) * 0.5, np.arange(1, 41) * 0.1
    eight = np.zeros((3, 8, 3))
    eight[..., 0] = np.array([[0.0], [5.0], [10.0]]) * t8
    forty = np.zeros((3, 40, 3))
    forty[..., 0] = np.array([[0.0], [5.0], [10.0]]) * t40
    assert check_vocabulary(forty)[1] == pytest.approx(0.1)
    cache = ScoringCache(open_source("synthetic-mini").scene(0))
    a, b = score_vocabulary(cache, eight), score_vocabulary(cache, forty)
    np.testing.assert_allclose(a["v1"]["PDMS"], b["v1"]["PDMS"], atol=1e-6)
    with pytest.raises(ValueError, match="7 poses do not cover 4 s"):
        check_vocabulary(np.zeros((2, 7, 3)))


def test_score_vocab_writes_decodable_chunks_and_resumes_a_killed_run(tmp_path):
    vocab = tmp_path / "vocab.npy"
    np.save(vocab, _vocab(64))
    out = tmp_path / "scores"
    manifest = score_vocab("synthetic-mini", vocab, out, limit=5, chunk=2, progress=False)
    assert manifest["scenes"] == 5 and [c["scenes"] for c in manifest["chunks"]] == [2, 2, 1]
    first = {f: (out / f).read_bytes() for f in ("chunk-00000.npz", "chunk-00001.npz", "chunk-00002.npz")}
    scores = read_vocab_scores(out)
    source = open_source("synthetic-mini")
    cache = ScoringCache(source.scene(3))
    decoded = scores.scores(source.token(3))
    reference = score(cache, np.load(vocab), "v2", previous_plans=np.load(vocab))
    np.testing.assert_array_equal(decoded["v2"]["NC"], reference.NC)
    np.testing.assert_allclose(decoded["v2"]["EPDMS"], reference.EPDMS, atol=1e-6)  # float32
    # a run killed after two chunks: the manifest and one chunk are gone, the rerun redoes only that
    (out / "manifest.json").unlink()
    (out / "chunk-00001.npz").unlink()
    score_vocab("synthetic-mini", vocab, out, limit=5, chunk=2, progress=False)
    assert {f: (out / f).read_bytes() for f in first} == first
    with pytest.raises(FingerprintMismatch, match="inputs.scenes"):
        score_vocab("synthetic-mini", vocab, out, limit=4, chunk=2, progress=False)
    score_vocab("synthetic-mini", vocab, out, limit=4, chunk=2, progress=False, overwrite=True)
    assert read_vocab_scores(out).manifest["scenes"] == 4


def test_a_cache_scores_its_own_version_and_the_other_is_undefined(tmp_path):
    vocab = tmp_path / "vocab.npy"
    np.save(vocab, _vocab(32))
    manifest = score_vocab(METRIC_CACHES / "v1", vocab, tmp_path / "out", limit=3, progress=False)
    assert manifest["failed"] == []
    scores = read_vocab_scores(tmp_path / "out")
    one = scores.scores(scores.tokens[0])
    assert np.all(np.isnan(one["v2"]["EPDMS"])) and np.all(np.isfinite(one["v1"]["PDMS"]))


@pytest.mark.xdist_group("ray")  # one Ray cluster at a time: `ray stop` ends them all
def test_score_vocab_runs_its_chunks_on_a_ray_cluster_started_with_ray_start(tmp_path):
    pytest.importorskip("ray", reason="ray is part of the test extras")
    ray_cli = shutil.which("ray", path=os.path.dirname(sys.executable))
    assert ray_cli, "the ray command is installed with ray"
    vocab = tmp_path / "vocab.npy"
    np.save(vocab, _vocab(48))
    temp = tempfile.mkdtemp(prefix="ray")  # short: Ray's socket paths must stay under 107 bytes
    token = Path(temp) / "auth_token"  # Ray >= 2.61 starts clusters with token authentication
    token.write_text(secrets.token_hex(32))
    environment = {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "PYTHONPATH": str(REPO),
        "RAY_AUTH_TOKEN_PATH": str(token),
    }
    start = [ray_cli, "start", "--head", "--num-cpus", "2", "--include-dashboard", "false", f"--temp-dir={temp}"]
    subprocess.run(start, check=True, capture_output=True, env=environment, timeout=120)
    try:
        command = [
            sys.executable,
            "-m",
            "navplan.evaluation.cli",
            "score-vocab",
            "--scenes",
            str(METRIC_CACHES / "v2"),
            "--vocab",
            str(vocab),
            "--out",
            str(tmp_path / "remote"),
            "--limit",
            "6",
            "--chunk",
            "2",
            "--ray",
            "auto",
        ]
        done = subprocess.run(command, capture_output=True, text=True, env=environment, cwd=REPO, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
    finally:
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, env=environment, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)
    score_vocab(METRIC_CACHES / "v2", vocab, tmp_path / "local", limit=6, chunk=2, progress=False)
    remote, local = read_vocab_scores(tmp_path / "remote"), read_vocab_scores(tmp_path / "local")
    assert remote.tokens == local.tokens
    for token in local.tokens:
        for name, values in local.scores(token)["v2"].items():
            np.testing.assert_array_equal(remote.scores(token)["v2"][name], values, err_msg=name)


def test_the_score_vocab_command_scores_a_split_and_refuses_a_bad_vocabulary(tmp_path):
    vocab = tmp_path / "vocab.npy"
    np.save(vocab, _vocab(16))
    command = [sys.executable, "-m", "navplan.evaluation.cli", "score-vocab", "--scenes", "synthetic-mini"]
    command += ["--vocab", str(vocab), "--limit", "3", "--out", str(tmp_path / "out")]
    done = subprocess.run(command, capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    scores = read_vocab_scores(tmp_path / "out")
    assert len(scores.tokens) == 3 and scores.scores(scores.tokens[0])["v1"]["PDMS"].shape == (16,)
    np.save(vocab, np.zeros((4, 7, 3)))
    bad = subprocess.run([*command[:-1], str(tmp_path / "other")], capture_output=True, text=True, cwd=REPO)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr and "7 poses" in bad.stderr
