"""`make bench` rows for NAVSIM users' workloads: a planning vocabulary scored on the bench scene
(`score_vocab`: plans/s per core at N = 4,096 and 16,384, per version, and the peak memory of one
call) and NAVSIM metric caches read from their `metric_cache.pkl` files (`metric_cache_load`: caches/s,
per cache version, on the 40 caches NAVSIM wrote for the reference scenes)."""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

import numpy as np

from experiments.one_thread import THREADS
from experiments.timing import WINDOWS, median_rate
from navplan.data.metric_cache import read_metric_cache
from navplan.data.metric_cache_files import find_metric_caches
from navplan.data.scene import Scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.vocabulary import score_vocabulary

CACHES = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "navsim_metric_cache"
VOCAB_SIZES = (4096, 16384)


def vocabulary(n: int, seed: int = 0) -> np.ndarray:
    """N trajectories spread as a planning vocabulary is: speeds 0 ... 20 m/s, turns up to +-45 degrees
    over 4 s, fixed by the seed (ego frame, 8 poses at 0.5 s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, 9) * 0.5
    speed = rng.uniform(0.0, 20.0, (n, 1))
    accel = rng.uniform(-2.0, 1.0, (n, 1))
    yaw_rate = rng.uniform(-np.pi / 16, np.pi / 16, (n, 1))
    distance = np.maximum(speed * t + 0.5 * accel * t**2, 0.0)
    distance = np.maximum.accumulate(distance, axis=1)
    heading = yaw_rate * t
    step = np.diff(np.concatenate([np.zeros((n, 1)), distance], axis=1), axis=1)
    plans = np.zeros((n, 8, 3))
    plans[..., 0] = np.cumsum(step * np.cos(heading), axis=1)
    plans[..., 1] = np.cumsum(step * np.sin(heading), axis=1)
    plans[..., 2] = heading
    return plans


def score_vocab_rows(scene: Scene) -> list[dict]:
    """Plans/s of `score_vocabulary` for one version at a time (as `navplan score-vocab --version`)."""
    cache = ScoringCache(scene)
    score_vocabulary(cache, vocabulary(64, seed=99))  # warm: PDM-Closed, the compiled kernels
    rows = []
    for n in VOCAB_SIZES:
        vocab = vocabulary(n)
        for version in ("v1", "v2"):
            rate = median_rate(lambda vocab=vocab, version=version: _score(cache, vocab, version))
            tracemalloc.start()
            _score(cache, vocab, version)
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            rows.append(
                {
                    "bench": "score_vocab",
                    "version": version,
                    "n": n,
                    "agents": scene.num_agents,
                    "threads": THREADS,
                    "plans_per_s": round(rate, 1),
                    "windows": WINDOWS,
                    "peak_mb": round(peak, 1),
                    "ec": cache.previous_state is not None and version == "v2",
                }
            )
    return rows


def _score(cache: ScoringCache, vocab: np.ndarray, version: str) -> int:
    score_vocabulary(cache, vocab, (version,))
    return len(vocab)


def metric_cache_load_rows() -> list[dict]:
    """Caches/s read and converted into scenes (`read_metric_cache`), the files already in the page cache."""
    rows = []
    for version in ("v1", "v2"):
        files = find_metric_caches(CACHES / version)
        for path in files:
            path.read_bytes()  # the figure is decoding, not the disk
        start = time.perf_counter()
        for path in files:
            read_metric_cache(path)
        seconds = time.perf_counter() - start
        rows.append(
            {
                "bench": "metric_cache_load",
                "version": version,
                "caches": len(files),
                "caches_per_s": round(len(files) / seconds, 1),
                "mean_kb": round(sum(p.stat().st_size for p in files) / len(files) / 1024, 1),
                "threads": THREADS,
            }
        )
    return rows
