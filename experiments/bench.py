"""`make bench`: speed figures as JSON lines (one core), on a fixed, checksummed bench scene.

The bench scene is a synthetic three-lane road with 50 agents within 60 m of the ego; the plans
are the logged future perturbed so that some collide and some leave the road.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import hashlib  # noqa: E402 (after the thread limits)
import json  # noqa: E402 (after the thread limits)
import sys  # noqa: E402 (after the thread limits)
import time  # noqa: E402 (after the thread limits)
import tracemalloc  # noqa: E402 (after the thread limits)
from dataclasses import replace  # noqa: E402 (after the thread limits)
from pathlib import Path  # noqa: E402 (after the thread limits)

import numpy as np  # noqa: E402 (after the thread limits)

from experiments.bench_env import (  # noqa: E402 (after the thread limits)
    highway_rows,
    single_env_rows,
    store_load_rows,
    vector_env_rows,
)
from experiments.bench_policy import plan_latency_rows  # noqa: E402 (after the thread limits)
from navplan.envs.atomic import strict_json  # noqa: E402 (after the thread limits)
from navplan.envs.constants import CATEGORIES  # noqa: E402 (after the thread limits)
from navplan.envs.data.json_scene import JsonScene, json_scene_to_dict, write_json_scene  # noqa: E402 (after the thread limits)
from navplan.envs.data.synthetic import generate_scene  # noqa: E402 (after the thread limits)
from navplan.envs.scene import Scene  # noqa: E402 (after the thread limits)
from navplan.envs.scoring.cache import ScoringCache  # noqa: E402 (after the thread limits)
from navplan.envs.scoring.scorer import score  # noqa: E402 (after the thread limits)

BENCH_FILE = Path("results") / "bench_scene.json"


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


def _time(fn, min_seconds: float = 1.0, min_calls: int = 3) -> float:
    fn()
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < min_seconds:
        fn()
        calls += 1
    return (time.perf_counter() - start) / calls


def score_bench(version: str, ks=(1, 16, 64, 256)) -> list[dict]:
    scene = bench_scene()
    cache = ScoringCache(scene)
    score(cache, bench_plans(scene, 2), version)  # warm: PDM-Closed, numba
    rows = []
    for k in ks:
        plans = bench_plans(scene, k)
        previous = plans if version == "v2" else None
        seconds = _time(lambda plans=plans, previous=previous: score(cache, plans, version, previous_plans=previous))
        tracemalloc.start()
        score(cache, plans, version, previous_plans=previous)
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        rows.append(
            {
                "bench": "score",
                "version": version,
                "k": k,
                "agents": scene.num_agents,
                "plans_per_s": round(k / seconds, 1),
                "peak_mb": round(peak, 2),
            }
        )
    return rows


def write_bench_scene() -> str:
    scene = bench_scene()
    write_json_scene(JsonScene(scene, ()), BENCH_FILE)
    return hashlib.sha256(json.dumps(json_scene_to_dict(JsonScene(scene, ())), sort_keys=True).encode()).hexdigest()


def main() -> int:
    digest = write_bench_scene()
    print(json.dumps({"bench": "bench_scene", "path": str(BENCH_FILE), "sha256": digest}), flush=True)
    for version in ("v1", "v2"):
        for row in score_bench(version):
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)
    for rows in (single_env_rows, vector_env_rows, highway_rows, store_load_rows, plan_latency_rows):
        for row in rows():
            print(json.dumps(strict_json(row), allow_nan=False), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
