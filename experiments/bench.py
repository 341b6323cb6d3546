"""`make bench`: speed figures as JSON lines (one thread, one core), on a committed, checksummed
bench scene (`experiments/data/bench_scene.json`; the bench stops if its SHA-256 differs).

The bench scene is a synthetic three-lane road with 50 agents within 60 m of the ego; the plans
are the logged future perturbed so that some collide and some leave the road. Every timed scorer
call gets a batch of its own, drawn before the clock starts, and nothing that depends on the
plans is kept between calls (the scene's scoring cache is, as in every use). Rewrite the scene
with `python -m experiments.bench --write-scene` (and update BENCH_SCENE_SHA256);
`--traffic` times only v2 scoring among log-replay and reactive traffic.
"""

from __future__ import annotations

from experiments.one_thread import THREADS  # first: the thread limits, before numpy or numba load

# isort: split

import hashlib
import itertools
import json
import os
import sys
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np

from experiments.bench_env import (
    highway_rows,
    single_env_rows,
    store_load_rows,
    vector_env_rows,
)
from experiments.bench_policy import plan_latency_rows
from experiments.bench_vocab import metric_cache_load_rows, score_vocab_rows
from experiments.timing import WINDOWS, median_rate
from navplan.core.atomic import strict_json
from navplan.data.constants import CATEGORIES
from navplan.data.json_scene import JsonScene, load_json_scene, write_json_scene
from navplan.data.scene import Scene
from navplan.data.synthetic import generate_scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score

BENCH_SCENE = Path(__file__).parent / "data" / "bench_scene.json"
BENCH_SCENE_SHA256 = "13bf848c28169f353445984e8840208169c79e988f40ddae517aa961ef57e703"


def bench_scene(num_agents: int = 50, seed: int = 7) -> Scene:
    """A synthetic road scene refilled with `num_agents` vehicles within 60 m of the ego."""
    base = generate_scene("synthetic-mini", 0)
    rng = np.random.default_rng(seed)
    ego = base.ego
    lanes = [lane for lane in base.map.lanes if not lane.connector]
    poses = np.zeros((num_agents, 11, 3))
    velocities = np.zeros((num_agents, 11, 2))
    placed = 0
    while placed < num_agents:
        lane = lanes[rng.integers(len(lanes))]
        line = lane.centerline
        i = int(rng.integers(0, len(line) - 2))
        start = line[i]
        if np.hypot(*(start - ego[:2])) > 60 or np.hypot(*(start - ego[:2])) < 6:
            continue
        d = line[i + 1] - line[i]
        heading = np.arctan2(d[1], d[0])
        speed = float(rng.uniform(0, 12))
        t = np.arange(11) * 0.5
        poses[placed, :, 0] = start[0] + np.cos(heading) * speed * t
        poses[placed, :, 1] = start[1] + np.sin(heading) * speed * t
        poses[placed, :, 2] = heading
        velocities[placed] = [np.cos(heading) * speed, np.sin(heading) * speed]
        placed += 1
    return replace(
        base,
        token="bench-scene",
        agent_ids=tuple(f"bench_{i}" for i in range(num_agents)),
        agent_categories=np.full(num_agents, CATEGORIES.index("vehicle")),
        agent_sizes=np.tile([4.8, 2.0, 1.6], (num_agents, 1)),
        agent_poses=poses,
        agent_velocities=velocities,
        agent_valid=np.ones((num_agents, 11), bool),
        agent_occluded=None,
    ).validate()


def load_bench_scene(path: Path = BENCH_SCENE, sha256: str = BENCH_SCENE_SHA256) -> Scene:
    """The committed bench scene, or SystemExit if its bytes are not the ones the figures were measured on."""
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    if digest != sha256:
        raise SystemExit(f"{path}: SHA-256 {digest} is not the bench scene's {sha256}; restore the file")
    return load_json_scene(path).scene


def bench_plans(scene: Scene, k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = scene.human_future[:8]
    t = np.arange(1, 9)[None, :] / 8.0
    lateral = rng.normal(0, 3.0, (k, 1)) * t**2  # some leave the road
    stretch = rng.uniform(0.5, 1.6, (k, 1))  # some run into traffic
    plans = np.repeat(base[None], k, axis=0)
    plans[..., 0] = base[None, :, 0] * stretch
    plans[..., 1] = base[None, :, 1] + lateral
    plans[..., 2] = base[None, :, 2] + np.arctan(2 * lateral / np.maximum(plans[..., 0], 1.0)) * 0.5
    return plans


def _plans_per_s(fn, batches: list) -> float:
    """Plans per second of fn(batch), each call on the next pre-drawn batch (the first, untimed,
    warms up): the median of `timing.WINDOWS` windows."""
    fn(batches[0])
    calls = itertools.count()

    def run_once() -> int:
        batch = batches[1 + next(calls) % (len(batches) - 1)]
        fn(batch)
        return len(batch)

    return median_rate(run_once, window_s=0.3)


def plan_pool(scene: Scene, k: int, plans_in_pool: int = 20_000) -> list[np.ndarray]:
    """Distinct batches of k plans, enough that a one-second timing rarely meets the same batch twice."""
    return [bench_plans(scene, k, seed) for seed in range(max(8, min(4096, plans_in_pool // k)))]


def score_bench(version: str, ks=(1, 16, 64, 256), traffic_agents: str = "non_reactive") -> list[dict]:
    """`score` rows; with reactive traffic each plan also rolls out the scene's IDM vehicles."""
    scene = load_bench_scene()
    cache = ScoringCache(scene)
    score(cache, bench_plans(scene, 2, seed=10**6), version, traffic_agents=traffic_agents)  # warm: PDM-Closed, numba
    reactive = traffic_agents == "reactive"
    rows = []
    for k in ks:
        pool = plan_pool(scene, k, 2_000 if reactive else 20_000)

        def call(plans, k=k):
            previous = plans if version == "v2" else None
            return score(cache, plans, version, previous_plans=previous, traffic_agents=traffic_agents)

        rate = _plans_per_s(call, pool)
        tracemalloc.start()
        call(pool[0])
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        rows.append(
            {
                "bench": "score",
                "version": version,
                "k": k,
                "agents": scene.num_agents,
                **({"traffic_agents": traffic_agents, "idm_vehicles": len(cache.traffic.vehicles)} if reactive else {}),
                "threads": THREADS,
                "plans_per_s": round(rate, 1),
                "windows": WINDOWS,
                "peak_mb": round(peak, 2),
                "fresh_batches": len(pool),
            }
        )
    return rows


REFERENCE_SCENES = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "vectors"
TRAFFIC_SCENES = ("p13_straight_adjacent", "p28_straight_mixed", "av2/av2_adcf7d18_j11", "av2/av2_7fab2350_j15")
"""Reference scenes from few to many vehicles: what reactive traffic costs beside the dense bench scene."""


def reference_traffic_rows(k: int = 64) -> list[dict]:
    """v2 `score` at K plans (the scene's candidates, perturbed) among log-replay and reactive traffic."""
    rows = []
    for name in TRAFFIC_SCENES:
        item = load_json_scene(REFERENCE_SCENES / f"{name}.json")
        cache = ScoringCache(item.scene)
        base = np.stack([c.poses for c in item.candidates])
        rng = np.random.default_rng(0)
        pool = [
            base[rng.integers(0, len(base), k)] + rng.normal(0, 0.3, (k, 8, 3)) * [1.0, 1.0, 0.02] for _ in range(16)
        ]
        for traffic in ("non_reactive", "reactive"):

            def call(plans, traffic=traffic, cache=cache):
                return score(cache, plans, "v2", traffic_agents=traffic)

            row = {"bench": "score_reference", "scene": Path(name).name, "version": "v2", "k": k}
            row["traffic_agents"] = traffic
            if traffic == "reactive":
                row["idm_vehicles"] = len(cache.traffic.vehicles)
            rows.append({**row, "threads": THREADS, "plans_per_s": round(_plans_per_s(call, pool), 1)})
    return rows


def write_bench_scene(path: Path = BENCH_SCENE) -> str:
    """Write the bench scene from its generator; returns the SHA-256 to put in BENCH_SCENE_SHA256."""
    write_json_scene(JsonScene(bench_scene(), ()), path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if "--write-scene" in args:
        print(write_bench_scene())
        return 0
    load_bench_scene()
    row = {"bench": "bench_scene", "path": "experiments/data/bench_scene.json", "sha256": BENCH_SCENE_SHA256}
    print(json.dumps({**row, "cpu": cpu_model(), "cores": os.cpu_count(), "threads": THREADS}), flush=True)
    if "--traffic" in args:  # only v2 `score` among log-replay and reactive traffic, in one run
        for traffic in ("non_reactive", "reactive"):
            for row in score_bench("v2", (1, 16, 64), traffic):
                print(json.dumps(strict_json(row), allow_nan=False), flush=True)
        for row in reference_traffic_rows():
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)
        return 0
    for version in ("v1", "v2"):
        for row in score_bench(version):
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)
    for row in score_bench("v2", (1, 16, 64), "reactive"):
        print(json.dumps(strict_json(row), allow_nan=False), flush=True)
    for row in score_vocab_rows(load_bench_scene()) + metric_cache_load_rows():
        print(json.dumps(strict_json(row), allow_nan=False), flush=True)
    for rows in (single_env_rows, vector_env_rows, highway_rows, store_load_rows, plan_latency_rows):
        for row in rows():
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
