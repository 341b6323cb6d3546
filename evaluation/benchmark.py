"""Benchmark runs at scale: `evaluate(policy, scenes, out)` -> one row per scene with every v1 and
v2 sub-score, PDMS, EPDMS (with EC where the source holds the previous frame, planning on it too),
tags, validity and error.

Rows are written in chunks (one parquet part per chunk, atomically) and merged at the end, so a
killed run resumes where it stopped and ends with the same file as an uninterrupted one. Latency
is not deterministic, so it goes to a sidecar `<out stem>.latency.parquet`, keeping the results
file reproducible. Chunks run in local worker processes or on a Ray cluster.
"""

from __future__ import annotations

import multiprocessing
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path
from typing import Optional

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from navplan.envs.atomic import atomic_path
from navplan.envs.data.sources import SceneSource, open_source
from navplan.envs.observation import ObservationConfig
from navplan.envs.scene_cache import SceneCache
from navplan.envs.scoring.scorer import score
from navplan.policies.base import Policy, stack_observations

V1 = ("NC", "DAC", "DDC", "EP", "TTC", "C", "PDMS")
V2 = ("NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC", "EPDMS")
COLUMNS = ("token", "log_name", "tags", "valid", "error", *[f"{n}_v1" for n in V1], *[f"{n}_v2" for n in V2])
NAVSIM_V1_TABLE = ("NC", "DAC", "DDC", "TTC", "C", "EP", "PDMS")
NAVSIM_V2_TABLE = ("NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC", "EPDMS")
CHUNK = 32


def make_policy(spec: str) -> Policy:
    """A rule-based policy by name, a saved `DiffusionPlanner` folder, or a JSON composition:
    `{"hybrid": [A, B], "scorer": S}` or `{"dual": [FAST, SLOW], "scorer": S, "gamma": g}` over
    saved planner / scorer folders (a string, so worker processes can rebuild it)."""
    from navplan.policies.rule_based import RULE_BASED

    if spec in RULE_BASED:
        return RULE_BASED[spec]()
    if spec.lstrip().startswith("{"):
        import json

        from navplan.selection.dual import DualDrive
        from navplan.selection.hybrid import HybridDrive
        from navplan.selection.scorer import TrajectoryScorer

        composed = json.loads(spec)
        scorer = TrajectoryScorer.load(composed["scorer"])
        if "hybrid" in composed:
            return HybridDrive([make_policy(b) for b in composed["hybrid"]], scorer)
        if "dual" in composed:
            fast, slow = (make_policy(b) for b in composed["dual"])
            return DualDrive(fast, slow, scorer, float(composed["gamma"]))
        raise ValueError(f"a composed policy needs 'hybrid' or 'dual', got keys {sorted(composed)}")
    folder = Path(spec)
    if (folder / "config.json").exists():
        from navplan.policies.planner import DiffusionPlanner

        return DiffusionPlanner.load(folder)
    raise ValueError(f"unknown policy {spec!r}: a name of {sorted(RULE_BASED)} or a saved planner folder")


@lru_cache(maxsize=2)
def _policy(spec: str) -> Policy:
    return make_policy(spec)


@lru_cache(maxsize=2)
def _scenes(spec: str) -> SceneCache:
    return SceneCache(open_source(spec), ObservationConfig(bev=True), size=4096)


def _row(policy: Policy, cache: SceneCache, index: int, tokens: dict) -> tuple[dict, float]:
    entry = cache.get(index)
    scene = entry.cache.scene
    row = {"token": scene.token, "log_name": scene.log_name, "tags": ",".join(scene.tags), "valid": True, "error": ""}
    try:
        start = time.perf_counter()
        plan = policy.plan(stack_observations([entry.observation]), [scene] if policy.requires_scene else None)[0]
        latency = (time.perf_counter() - start) * 1000
        v1 = score(entry.cache, plan[None], "v1")
        previous = None
        if scene.previous_token in tokens and scene.previous_ego is not None:
            before = cache.get(tokens[scene.previous_token])
            previous = policy.plan(stack_observations([before.observation]), [before.cache.scene] if policy.requires_scene else None)
        v2 = score(entry.cache, plan[None], "v2", previous_plans=previous)
        row.update({f"{n}_v1": float(getattr(v1, n)[0]) for n in V1})
        row.update({f"{n}_v2": float(getattr(v2, n)[0]) for n in V2})
    except Exception as error:  # a failing scene is recorded and the run goes on
        latency = float("nan")
        row.update(valid=False, error=f"{type(error).__name__}: {error}"[:500])
        row.update({f"{n}_v1": float("nan") for n in V1})
        row.update({f"{n}_v2": float("nan") for n in V2})
    return row, latency


def _latency_path(part: Path) -> Path:
    """The latency sidecar of a results part, in the same folder: part-00003.latency.parquet."""
    return part.with_name(part.stem + ".latency.parquet")


def run_chunk(policy_spec: str, scenes_spec: str, indices: list[int], part: str) -> int:
    policy, cache = _policy(policy_spec), _scenes(scenes_spec)
    tokens = {cache.source.token(i): i for i in range(len(cache))}
    rows, latencies = zip(*(_row(policy, cache, i, tokens) for i in indices))
    table = pa.Table.from_pylist(list(rows), schema=_schema())
    with atomic_path(part, suffix=".parquet") as tmp:
        pq.write_table(table, tmp)
    latency = pa.table({"token": [r["token"] for r in rows], "latency_ms": list(latencies)})
    with atomic_path(_latency_path(Path(part)), suffix=".parquet") as tmp:
        pq.write_table(latency, tmp)
    return len(indices)


def _schema() -> pa.Schema:
    fields = [pa.field("token", pa.string()), pa.field("log_name", pa.string()), pa.field("tags", pa.string()),
              pa.field("valid", pa.bool_()), pa.field("error", pa.string())]
    return pa.schema(fields + [pa.field(c, pa.float64()) for c in COLUMNS[5:]])


def _part_ok(path: Path, count: int) -> bool:
    try:
        return path.exists() and _latency_path(path).exists() and pq.read_metadata(path).num_rows == count
    except Exception:
        return False


def evaluate(policy: str, scenes: str, out: str | Path, workers: int = 1, ray_address: Optional[str] = None, limit: Optional[int] = None,
             progress: bool = True) -> pa.Table:
    """Evaluate a policy (name or saved planner folder) on a scene source; returns the results table
    joined with latency. Resumes from `<out>.parts/` if a previous run was interrupted."""
    out = Path(out)
    source: SceneSource = open_source(scenes)
    count = len(source) if limit is None else min(limit, len(source))
    chunks = [list(range(i, min(i + CHUNK, count))) for i in range(0, count, CHUNK)]
    parts_dir = out.with_name(out.name + ".parts")
    parts_dir.mkdir(parents=True, exist_ok=True)
    parts = [parts_dir / f"part-{k:05d}.parquet" for k in range(len(chunks))]
    todo = [k for k, p in enumerate(parts) if not _part_ok(p, len(chunks[k]))]
    with tqdm(total=count, initial=count - sum(len(chunks[k]) for k in todo), desc=f"evaluate {policy}", disable=not progress) as bar:
        if ray_address is not None:
            import ray

            ray.init(address=ray_address, ignore_reinit_error=True, log_to_driver=False)
            remote = ray.remote(run_chunk)
            for done in ray.get([remote.remote(policy, scenes, chunks[k], str(parts[k])) for k in todo]):
                bar.update(done)
        elif workers > 1 and len(todo) > 1:
            with ProcessPoolExecutor(min(workers, len(todo)), mp_context=multiprocessing.get_context("spawn")) as pool:
                for done in pool.map(run_chunk, [policy] * len(todo), [scenes] * len(todo), [chunks[k] for k in todo], [str(parts[k]) for k in todo]):
                    bar.update(done)
        else:
            for k in todo:
                bar.update(run_chunk(policy, scenes, chunks[k], str(parts[k])))
    results = pa.concat_tables([pq.read_table(p) for p in parts]) if parts else pa.Table.from_pylist([], schema=_schema())
    latency = pa.concat_tables([pq.read_table(_latency_path(p)) for p in parts]) if parts else None
    with atomic_path(out, suffix=".parquet") as tmp:
        pq.write_table(results, tmp)
    if latency is not None:
        with atomic_path(out.with_name(out.stem + ".latency.parquet"), suffix=".parquet") as tmp:
            pq.write_table(latency, tmp)
        results = results.append_column("latency_ms", latency.column("latency_ms"))
    shutil.rmtree(parts_dir)
    return results


def summary(table: pa.Table) -> dict:
    """Means over the valid rows (fractions), in NAVSIM's columns, overall and per tag."""
    rows = [r for r in table.to_pylist() if r["valid"]]

    def means(subset: list[dict]) -> dict:
        out = {"scenes": len(subset)}
        for name in NAVSIM_V1_TABLE:
            out[f"{name}_v1"] = _mean([r[f"{name}_v1"] for r in subset])
        for name in NAVSIM_V2_TABLE:
            out[f"{name}_v2"] = _mean([r[f"{name}_v2"] for r in subset])
        return out

    tags = sorted({t for r in rows for t in r["tags"].split(",") if t})
    return {"all": means(rows), "invalid": table.num_rows - len(rows), "by_tag": {t: means([r for r in rows if t in r["tags"].split(",")]) for t in tags}}


def _mean(values: list[float]) -> float:
    array = np.array(values, dtype=np.float64)
    return float(np.nanmean(array)) if array.size and not np.all(np.isnan(array)) else float("nan")


def markdown_summary(result: dict, version: str = "v1") -> str:
    names = NAVSIM_V1_TABLE if version == "v1" else NAVSIM_V2_TABLE
    lines = ["| set | scenes | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for label, row in [("all", result["all"]), *result["by_tag"].items()]:
        lines.append(f"| {label} | {row['scenes']} | " + " | ".join(f"{100 * row[f'{n}_{version}']:.1f}" for n in names) + " |")
    return "\n".join(lines)


def csv_summary(result: dict) -> str:
    header = ["set", "scenes", *[f"{n}_v1" for n in NAVSIM_V1_TABLE], *[f"{n}_v2" for n in NAVSIM_V2_TABLE]]
    lines = [",".join(header)]
    for label, row in [("all", result["all"]), *result["by_tag"].items()]:
        lines.append(",".join([label, str(row["scenes"])] + [f"{row[h]:.6f}" for h in header[2:]]))
    return "\n".join(lines)


def run_benchmark(policy: str, scenes: str, out: str, workers: int = 1, ray_address: Optional[str] = None, limit: Optional[int] = None) -> int:
    table = evaluate(policy, scenes, out, workers, ray_address, limit)
    result = summary(table)
    stem = Path(out).with_suffix("")
    with atomic_path(f"{stem}.md") as tmp:
        tmp.write_text(markdown_summary(result, "v1") + "\n\n" + markdown_summary(result, "v2") + "\n")
    with atomic_path(f"{stem}.csv") as tmp:
        tmp.write_text(csv_summary(result) + "\n")
    print(markdown_summary(result, "v1"))
    print(f"{table.num_rows} scenes, {result['invalid']} invalid; tables in {stem}.md and {stem}.csv")
    return 0
