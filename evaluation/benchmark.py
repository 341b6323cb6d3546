"""Benchmark runs at scale: `evaluate(policy, scenes, out)` -> one row per scene with every v1 and
v2 sub-score, PDMS, EPDMS (with EC where the source holds the previous frame, planning on it too),
tags, validity and error.

`policy` is anything `evaluation.policy_spec.resolve_policy` takes (a `Policy`, a callable, a
built-in name, a saved planner folder, `package.module:Name`); `scenes` anything `open_source`
takes. The policy is called on batches of `batch_size` scenes, with the observation it asks for
(`observation_config`, else the env's default); a batch that fails is replanned scene by scene, so
one bad scene is recorded as invalid (with its error) and the rest are scored.

Rows are written in chunks (one parquet part per chunk, atomically) and merged at the end. The
parts folder and every part carry the run's fingerprint (`core.fingerprint`: policy, scenes,
limit, batch size, observation, scorer, code), so a killed run resumes only its own unfinished
chunks and ends with the same file as an uninterrupted one, and a run with other arguments is
refused (or starts over with `overwrite`). The output is locked while it is written. Latency is
not deterministic, so it goes to a sidecar `<out stem>.latency.parquet`, keeping the results file
reproducible. Chunks run in local worker processes (which die with their parent) or on a Ray cluster.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import shutil
import sys
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from navplan.core.atomic import atomic_path, write_json
from navplan.core.fingerprint import (
    FingerprintMismatch,
    check_fingerprint,
    check_output_file,
    claim_parts,
    digest,
    make_fingerprint,
    output_lock,
)
from navplan.core.object_spec import UserCodeError, user_call
from navplan.core.processes import process_pool
from navplan.data.geometry import relative_to_absolute
from navplan.data.scene_source import source_fingerprint
from navplan.envs.observation import ObservationConfig
from navplan.envs.scene_cache import SceneCache, SceneEntry
from navplan.evaluation.frame_pairs import with_paired_ec
from navplan.evaluation.policy_spec import PolicySpec, policy_label, resolve_policy
from navplan.policies.base import Policy, check_plans_shape, stack_observations
from navplan.scoring.metric_table import score_names
from navplan.scoring.scorer import SCORER_VERSION, score
from navplan.scoring.traffic.parameters import (
    NON_REACTIVE,
    REACTIVE,
    check_cache_lanes_available,
    check_traffic_agents,
)
from navplan.sources.catalog import open_source

V1 = score_names("v1")
V2 = score_names("v2")
COLUMNS = ("token", "log_name", "tags", "valid", "error", *[f"{n}_v1" for n in V1], *[f"{n}_v2" for n in V2])
TWO_STAGE_COLUMNS = ("frame_type", "start_time", "endpoint_x", "endpoint_y", "start_point_x", "start_point_y")
"""With `two_stage`, what NAVSIM's `run_pdm_score` keeps of each token for the aggregation, and `states_v2`
(the plan's 41 x 11 simulated states, flat), from which the two-frame comfort of each pair is computed."""
NAVSIM_V1_TABLE = ("NC", "DAC", "DDC", "TTC", "C", "EP", "PDMS")  # the order of NAVSIM's v1 leaderboard
assert sorted(NAVSIM_V1_TABLE) == sorted(V1)
NAVSIM_V2_TABLE = V2
CHUNK = 32
BATCH_SIZE = 32
FINGERPRINT_KEY = b"navplan_fingerprint"


@dataclass(frozen=True)
class Job:
    """What a worker needs to rebuild the run: the policy and the scenes as specs (strings) or
    pickled objects, the observation and the batch size. Sent once per worker, not per chunk."""

    policy: tuple[str, Any]  # ("spec", text) or ("pickle", bytes)
    policy_kwargs: str  # JSON
    scenes: tuple[str, Any]
    observation: ObservationConfig
    batch_size: int
    key: str  # the run's fingerprint digest: a worker builds each job once
    two_stage: bool = False
    traffic_agents: str = NON_REACTIVE


_WORKER: dict[str, Any] = {}  # in a worker process: the job's policy and scene cache, built once


def worker_ref(value: Any, what: str) -> tuple[str, Any]:
    """A value for worker processes: a spec as text, anything else pickled (or a named error)."""
    if isinstance(value, (str, Path)):
        return ("spec", str(value))
    try:
        return ("pickle", pickle.dumps(value))
    except Exception as error:
        raise ValueError(
            f"the {what} object cannot be sent to worker processes ({type(error).__name__}: {error}); "
            "pass it as a 'package.module:Name' spec, or run with one worker"
        ) from None


def from_worker_ref(ref: tuple[str, Any]) -> Any:
    kind, value = ref
    return value if kind == "spec" else pickle.loads(value)


def install_job(job: Job) -> None:
    """A worker's initializer: build the job's policy and scene cache once for all its chunks."""
    _WORKER["policy"] = resolve_policy(from_worker_ref(job.policy), json.loads(job.policy_kwargs))
    _WORKER["scenes"] = SceneCache(open_source(from_worker_ref(job.scenes)), job.observation, size=4096)
    _WORKER["batch_size"] = job.batch_size
    _WORKER["key"] = job.key
    _WORKER["two_stage"] = job.two_stage
    _WORKER["traffic_agents"] = job.traffic_agents


def run_chunk(indices: list[int], part: str, job: Job | None = None) -> int:
    """Score one chunk of scenes into a parquet part (and its latency sidecar), atomically, with
    the worker's installed job (`job` installs it first where no initializer ran: a Ray task); the
    part carries the job's fingerprint digest."""
    if job is not None and _WORKER.get("key") != job.key:
        install_job(job)
    return write_part(
        _WORKER["policy"],
        _WORKER["scenes"],
        indices,
        Path(part),
        _WORKER["key"],
        _WORKER["batch_size"],
        _WORKER["two_stage"],
        _WORKER["traffic_agents"],
    )


def write_part(
    policy: Policy,
    cache: SceneCache,
    indices: list[int],
    part: Path,
    fingerprint_digest: str,
    batch_size: int,
    two_stage: bool = False,
    traffic_agents: str = NON_REACTIVE,
) -> int:
    tokens = cache.token_index
    entries, failed = _entries(cache, indices)
    built = [j for j, entry in enumerate(entries) if entry is not None]
    plans, errors, latency, batches = (
        [None] * len(indices),
        list(failed),
        [float("nan")] * len(indices),
        [0] * len(indices),
    )
    for j, plan, error, ms, size in zip(built, *_plans(policy, [entries[j] for j in built], batch_size), strict=False):
        plans[j], errors[j], latency[j], batches[j] = plan, error, ms, size
    previous = {}  # EC: the plan the policy makes on the previous frame, where the source holds it
    wanted = [
        j
        for j in built
        if errors[j] is None
        and entries[j].cache.scene.previous_ego is not None
        and entries[j].cache.scene.previous_token in tokens
    ]
    before, before_failed = _entries(cache, [tokens[entries[j].cache.scene.previous_token] for j in wanted])
    for j, error in zip(wanted, before_failed, strict=False):
        previous[j] = error
    have = [j for j, entry in zip(wanted, before, strict=False) if entry is not None]
    for j, plan, error, _, _ in zip(
        have, *_plans(policy, [e for e in before if e is not None], batch_size), strict=False
    ):
        previous[j] = plan if error is None else error
    rows = [
        _row(cache, index, entries[j], plans[j], errors[j], previous.get(j), two_stage, traffic_agents)
        for j, index in enumerate(indices)
    ]
    metadata = {FINGERPRINT_KEY: fingerprint_digest.encode()}
    with atomic_path(part, suffix=".parquet") as tmp:
        pq.write_table(pa.Table.from_pylist(rows, schema=_schema(two_stage).with_metadata(metadata)), tmp)
    sidecar = pa.table({"token": [r["token"] for r in rows], "latency_ms": latency, "batch_size": batches})
    with atomic_path(latency_path(part), suffix=".parquet") as tmp:
        pq.write_table(sidecar.replace_schema_metadata(metadata), tmp)
    return len(indices)


def _entries(cache: SceneCache, indices: Sequence[int]) -> tuple[list, list]:
    """Each scene's cache entry (None where the scene could not be built) and the error (None where it could)."""
    entries, errors = [], []
    for index in indices:
        try:
            entries.append(cache.get(index))
            errors.append(None)
        except Exception as error:  # a scene that cannot be built is an invalid row, not the end of the run
            entries.append(None)
            errors.append(error)
    return entries, errors


def _plans(policy: Policy, entries: Sequence[SceneEntry], batch_size: int) -> tuple[list, list, list[float], list[int]]:
    """Plans [8, 3] per entry (None where planning failed), the error per entry (None where it did
    not), each entry's share of its batch's wall time (ms) and the size of the batch it was planned in."""
    plans, errors, latency, sizes = [], [], [], []
    for start in range(0, len(entries), batch_size):
        batch = entries[start : start + batch_size]
        began = time.perf_counter()
        try:
            out = list(_plan(policy, batch))
            failed = [None] * len(batch)
            size = len(batch)
            took = [(time.perf_counter() - began) * 1000 / len(batch)] * len(batch)
        # one bad scene must not sink the batch: plan them one by one (timed alone, not with the failed try)
        except Exception:
            out, failed, took, size = [], [], [], 1
            for entry in batch:
                began = time.perf_counter()
                try:
                    out.append(_plan(policy, [entry])[0])
                    failed.append(None)
                except Exception as error:
                    out.append(None)
                    failed.append(error)
                took.append((time.perf_counter() - began) * 1000)
        plans += out
        errors += failed
        latency += [ms if e is None else float("nan") for ms, e in zip(took, failed, strict=False)]
        sizes += [size] * len(batch)
    return plans, errors, latency, sizes


def _plan(policy: Policy, batch: Sequence[SceneEntry]) -> np.ndarray:
    obs = stack_observations([e.observation for e in batch])
    scenes = [e.cache.scene for e in batch] if policy.requires_scene else None
    plans = user_call(f"policy {policy.name!r}: plan()", policy.plan, obs, scenes)
    return check_plans_shape(plans, len(batch), policy.name)


def _row(
    cache: SceneCache,
    index: int,
    entry: SceneEntry | None,
    plan: np.ndarray | None,
    error: Exception | None,
    previous,
    two_stage: bool = False,
    traffic_agents: str = NON_REACTIVE,
) -> dict:
    if entry is None:
        row = {"token": cache.source.token(index), "log_name": "", "tags": "", "valid": True, "error": ""}
    else:
        scene = entry.cache.scene
        row = {
            "token": scene.token,
            "log_name": scene.log_name,
            "tags": ",".join(scene.tags),
            "valid": True,
            "error": "",
        }
    try:
        if error is not None:
            raise error
        if isinstance(previous, Exception):  # this frame's plan still counts; only its EC goes undefined
            row["error"] = f"EC not scored: previous frame: {type(previous).__name__}: {previous}"[:500]
            previous = None
        for version, names in (("v1", V1), ("v2", V2)):
            if version not in entry.cache.versions:  # a metric cache scores its own version only
                row.update({f"{n}_{version}": float("nan") for n in names})
                continue
            prev = None if previous is None or version == "v1" else previous[None]
            traffic = traffic_agents if version == "v2" else NON_REACTIVE  # NAVSIM v1.1 replays logs only
            result = score(entry.cache, plan[None], version, previous_plans=prev, traffic_agents=traffic)
            row.update({f"{n}_{version}": float(getattr(result, n)[0]) for n in names})
            if two_stage and version == "v2":
                row.update(_two_stage_fields(entry.cache, plan, result.states[0]))
    except Exception as failure:  # a failing scene is recorded and the run goes on
        if os.environ.get("NAVPLAN_DEBUG"):  # `navplan --debug`: where it failed, not only what
            traceback.print_exception(failure, file=sys.stderr)
        said = str(failure) if isinstance(failure, UserCodeError) else f"{type(failure).__name__}: {failure}"
        row.update(valid=False, error=said[:500])  # a user's code: where it raised, what and why
        row.update({f"{n}_v1": float("nan") for n in V1})
        row.update({f"{n}_v2": float("nan") for n in V2})
    if two_stage:
        for name in TWO_STAGE_COLUMNS:
            row.setdefault(name, float("nan") if name != "frame_type" else "")
        row.setdefault("states_v2", None)
    return row


def _two_stage_fields(cache, plan: np.ndarray, states: np.ndarray) -> dict:
    """What `run_pdm_score` records of a token: its time, the plan's absolute endpoint, the rear axle now."""
    ego = cache.scene.ego
    end = relative_to_absolute(ego[:3], plan[-1:])[0]
    return {
        "frame_type": cache.scene.frame_type,
        "start_time": cache.scene.timestamp_us * 1e-6,
        "endpoint_x": float(end[0]),
        "endpoint_y": float(end[1]),
        "start_point_x": float(ego[0]),
        "start_point_y": float(ego[1]),
        "states_v2": states.ravel().tolist(),
    }


def latency_path(part: Path) -> Path:
    """The latency sidecar of a results file or part, in the same folder: part-00003.latency.parquet."""
    return part.with_name(part.stem + ".latency.parquet")


def _schema(two_stage: bool = False) -> pa.Schema:
    fields = [
        pa.field("token", pa.string()),
        pa.field("log_name", pa.string()),
        pa.field("tags", pa.string()),
        pa.field("valid", pa.bool_()),
        pa.field("error", pa.string()),
    ]
    fields += [pa.field(c, pa.float64()) for c in COLUMNS[5:]]
    if two_stage:
        fields += [pa.field("frame_type", pa.string())]
        fields += [pa.field(c, pa.float64()) for c in TWO_STAGE_COLUMNS[1:]]
        fields += [pa.field("states_v2", pa.list_(pa.float64()))]
    return pa.schema(fields)


def _part_ok(path: Path, count: int, fingerprint_digest: str) -> bool:
    """A finished part of this run: both files complete, with this run's fingerprint."""
    try:
        metadata = pq.read_metadata(path)
        return (
            metadata.num_rows == count
            and latency_path(path).exists()
            and pq.read_metadata(latency_path(path)).num_rows == count
            and (metadata.metadata or {}).get(FINGERPRINT_KEY) == fingerprint_digest.encode()
        )
    except Exception:
        return False


def recorded_fingerprint(path: str | Path) -> dict | None:
    """The fingerprint a finished results parquet was written with (None if it has none)."""
    try:
        metadata = pq.read_schema(path).metadata or {}
        return json.loads(metadata[FINGERPRINT_KEY]) if FINGERPRINT_KEY in metadata else None
    except (OSError, ValueError, pa.ArrowException):
        return None


def evaluate(
    policy: PolicySpec,
    scenes: Any,
    out: str | Path,
    workers: int = 1,
    ray_address: str | None = None,
    limit: int | None = None,
    progress: bool = True,
    batch_size: int = BATCH_SIZE,
    policy_kwargs: dict | None = None,
    overwrite: bool = False,
    two_stage: bool = False,
    traffic_agents: str | None = None,
) -> pa.Table:
    """Evaluate a policy on a scene source into `out` (.parquet; the tables `write_tables` writes go
    beside it); returns the results table joined with latency. Resumes from `<out>.parts/` if a run
    of the same fingerprint was interrupted; returns the finished file if it already holds this run
    (made by this code). `two_stage` keeps what two-stage EPDMS aggregates (`TWO_STAGE_COLUMNS`), as
    does a source whose frames are paired by their log for EC (metric caches: `frame_pairs`).
    `traffic_agents`: the v2 scores' traffic, "non_reactive" or "reactive"; None takes NAVSIM's
    default (reactive for two-stage, log replay otherwise). v1 scores always replay the logs."""
    for name, value in (("workers", workers), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ValueError(f"limit must be a positive integer or None, got {limit!r}")
    traffic = check_traffic_agents(
        (REACTIVE if two_stage else NON_REACTIVE) if traffic_agents is None else traffic_agents
    )
    out = check_output_file(out, ".parquet", "the results table, with its tables and latency sidecar beside it")
    with output_lock(out):
        source = open_source(scenes)
        built = resolve_policy(policy, policy_kwargs)
        observation = built.observation_config or ObservationConfig()
        pairs_by_log = bool(getattr(source, "pairs_frames_by_log", False))  # EC from the log's frame order
        if traffic == REACTIVE and pairs_by_log:
            check_cache_lanes_available("traffic_agents")
        keep_rollouts = two_stage or pairs_by_log
        fingerprint = make_fingerprint(
            policy=built.fingerprint(),
            policy_kwargs=policy_kwargs or {},
            scenes=source_fingerprint(source),
            limit=limit,
            batch_size=batch_size,
            observation=dataclasses.asdict(observation),
            scorer=SCORER_VERSION,
            **({"traffic_agents": traffic} if traffic != NON_REACTIVE else {}),
            columns=COLUMNS + ((*TWO_STAGE_COLUMNS, "states_v2") if keep_rollouts else ()),
        )
        if out.exists() and not overwrite:
            check_fingerprint(recorded_fingerprint(out), fingerprint, str(out), finished=True, same_code=True)
            # left by a run killed after writing `out`
            shutil.rmtree(out.with_name(out.name + ".parts"), ignore_errors=True)
            table = _with_latency(pq.read_table(out), out)
            write_tables(table, out)
            return table
        parts_dir = out.with_name(out.name + ".parts")
        claim_parts(parts_dir, fingerprint, overwrite)
        key = digest(fingerprint)
        count = len(source) if limit is None else min(limit, len(source))
        size = max(CHUNK, batch_size)  # a chunk holds at least one whole batch
        chunks = [list(range(i, min(i + size, count))) for i in range(0, count, size)]
        parts = [parts_dir / f"part-{k:05d}.parquet" for k in range(len(chunks))]
        todo = [k for k, p in enumerate(parts) if not _part_ok(p, len(chunks[k]), key)]
        with tqdm(
            total=count,
            initial=count - sum(len(chunks[k]) for k in todo),
            desc=f"evaluate {policy_label(policy)}",
            disable=not progress,
        ) as bar:
            if ray_address is None and (workers == 1 or len(todo) <= 1):
                cache = SceneCache(source, observation, size=4096)
                for k in todo:
                    bar.update(write_part(built, cache, chunks[k], parts[k], key, batch_size, keep_rollouts, traffic))
            else:
                job = Job(
                    worker_ref(policy, "policy"),
                    json.dumps(policy_kwargs or {}),
                    worker_ref(scenes, "scene source"),
                    observation,
                    batch_size,
                    key,
                    keep_rollouts,
                    traffic,
                )
                if ray_address is not None:
                    for done in ray_tasks(ray_address, run_chunk, job, [(chunks[k], str(parts[k])) for k in todo]):
                        bar.update(done)
                else:
                    with process_pool(min(workers, len(todo)), install_job, (job,)) as pool:
                        for done in pool.map(run_chunk, [chunks[k] for k in todo], [str(parts[k]) for k in todo]):
                            bar.update(done)
        metadata = {FINGERPRINT_KEY: json.dumps(fingerprint).encode()}
        results = (
            pa.concat_tables([pq.read_table(p) for p in parts])
            if parts
            else pa.Table.from_pylist([], schema=_schema(keep_rollouts))
        )
        if pairs_by_log:
            results = with_paired_ec(results)
        latency = pa.concat_tables([pq.read_table(latency_path(p)) for p in parts]) if parts else None
        if latency is not None:  # the sidecar first: a finished `out` always has its own beside it
            with atomic_path(latency_path(out), suffix=".parquet") as tmp:
                pq.write_table(latency.replace_schema_metadata(metadata), tmp)
        with atomic_path(out, suffix=".parquet") as tmp:
            pq.write_table(results.replace_schema_metadata(metadata), tmp)
        shutil.rmtree(parts_dir)
        table = _with_latency(pq.read_table(out), out)
        write_tables(table, out)
        return table


def ray_tasks(address: str, function, job, chunks: list[tuple]):
    """The results of `function(*chunk, job)` for each chunk, run as Ray tasks on the cluster at
    `address` as they finish; the job is put in the object store once."""
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs ray: pip install 'navplan[ray]'") from None
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    job_ref = ray.put(job)
    remote = ray.remote(function)
    pending = [remote.remote(*chunk, job_ref) for chunk in chunks]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        yield ray.get(ready[0])


def _with_latency(results: pa.Table, out: Path) -> pa.Table:
    sidecar = latency_path(out)
    if results.num_rows and sidecar.exists():
        return results.append_column("latency_ms", pq.read_table(sidecar).column("latency_ms"))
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
    return {
        "all": means(rows),
        "invalid": table.num_rows - len(rows),
        "by_tag": {t: means([r for r in rows if t in r["tags"].split(",")]) for t in tags},
    }


def _mean(values: list[float]) -> float:
    array = np.array(values, dtype=np.float64)
    return float(np.nanmean(array)) if array.size and not np.all(np.isnan(array)) else float("nan")


def _percent(value: float) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{100 * value:.1f}"


def markdown_summary(result: dict, version: str = "v1") -> str:
    names = NAVSIM_V1_TABLE if version == "v1" else NAVSIM_V2_TABLE
    lines = ["| set | scenes | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for label, row in [("all", result["all"]), *result["by_tag"].items()]:
        lines.append(
            f"| {label} | {row['scenes']} | " + " | ".join(_percent(row[f"{n}_{version}"]) for n in names) + " |"
        )
    return "\n".join(lines)


def csv_summary(result: dict) -> str:
    header = ["set", "scenes", *[f"{n}_v1" for n in NAVSIM_V1_TABLE], *[f"{n}_v2" for n in NAVSIM_V2_TABLE]]
    lines = [",".join(header)]
    for label, row in [("all", result["all"]), *result["by_tag"].items()]:
        lines.append(
            ",".join(
                [label, str(row["scenes"])] + ["" if not np.isfinite(row[h]) else f"{row[h]:.6f}" for h in header[2:]]
            )
        )
    return "\n".join(lines)


def failures(table: pa.Table, most: int = 10) -> list[str]:
    """'token: error' of the invalid rows (the first `most`)."""
    rows = [r for r in table.select(["token", "valid", "error"]).to_pylist() if not r["valid"]]
    return [f"{r['token']}: {r['error']}" for r in rows[:most]]


def write_tables(table: pa.Table, out: str | Path) -> None:
    """`<stem>.md` (v1 and v2 tables), `<stem>.csv` and `<stem>.json` (the summary with the run's
    fingerprint, strict JSON) beside the results."""
    result = summary(table)
    stem = Path(out).with_suffix("")
    with atomic_path(f"{stem}.md") as tmp:
        tmp.write_text(markdown_summary(result, "v1") + "\n\n" + markdown_summary(result, "v2") + "\n")
    with atomic_path(f"{stem}.csv") as tmp:
        tmp.write_text(csv_summary(result) + "\n")
    write_json(f"{stem}.json", {**result, "fingerprint": recorded_fingerprint(out)})


__all__ = ["evaluate", "summary", "write_tables", "failures", "markdown_summary", "FingerprintMismatch"]
