"""`navplan score-vocab --scenes S --vocab V.npy --out DIR`: one planning vocabulary scored on every scene.

What trajectory scorers of the Hydra-MDP / GTRS family train on: N fixed trajectories (`V.npy`,
[N, T, 3] in the ego frame, T poses over 4 s: 8 at 0.5 s as NAVSIM's `Trajectory`, or 40 at 0.1 s)
with every v1 and v2 sub-score on every scene (`scoring.vocabulary`; a metric cache scores its
own version, the other is left undefined). The output folder holds:

- `chunk-00000.npz`, ...: `tokens` [S] and, per version and sub-score, `v1_NC` ... `v2_EPDMS` [S, N]:
  the discrete sub-scores as uint8 (the value times 2: 0, 1, 2; 255 where undefined), EP, PDMS and
  EPDMS as float32 (NaN where undefined), and `failed` (one JSON line per scene that could not be
  scored, its rows all undefined); each chunk carries the run's fingerprint digest;
- `fingerprint.json` (what the run is of: scenes, vocabulary, versions, chunk size, scorer, code) and,
  once every chunk is done, `manifest.json` (the chunks, the encoding, the failures).

Chunks are written atomically as they finish; a rerun resumes the unfinished ones, a run of other
inputs is refused by name (or starts over with `--overwrite`), and the folder is locked while a run
writes it. Memory is bounded by one chunk (scenes x N x 21 bytes per version) and one batch of plans.
`read_vocab_scores(DIR)` decodes the folder back into float arrays.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from navplan.core.atomic import atomic_path, write_json
from navplan.core.fingerprint import (
    check_fingerprint,
    claim_parts,
    digest,
    make_fingerprint,
    output_lock,
    read_fingerprint,
)
from navplan.core.processes import process_pool
from navplan.data.scene_source import source_fingerprint
from navplan.evaluation.benchmark import from_worker_ref, ray_tasks, worker_ref
from navplan.evaluation.cli.commands import Command, add_scenes_argument, add_traffic_agents_argument, positive_int
from navplan.scoring.cache import ScoringCache
from navplan.scoring.metric_table import score_names
from navplan.scoring.scorer import SCORER_VERSION
from navplan.scoring.traffic.parameters import (
    NON_REACTIVE,
    REACTIVE,
    check_cache_lanes_available,
    check_traffic_agents,
)
from navplan.scoring.vocabulary import check_vocabulary, score_vocabulary
from navplan.sources.catalog import open_source
from navplan.sources.store import write_npz

FORMAT = "navplan_vocab_scores/1"
CONTINUOUS = frozenset({"EP", "PDMS", "EPDMS"})
UNDEFINED = 255
CHUNK_SCENES = 16


def columns(versions: tuple[str, ...]) -> list[tuple[str, str]]:
    """(version, sub-score) of every array a chunk holds, in order."""
    return [(v, name) for v in versions for name in score_names(v)]


def encode(values: np.ndarray, name: str) -> np.ndarray:
    """A sub-score's values as stored: float32, or uint8 of twice the value (255 for NaN)."""
    if name in CONTINUOUS:
        return values.astype(np.float32)
    doubled = np.where(np.isnan(values), UNDEFINED, np.round(np.nan_to_num(values) * 2.0))
    if not np.all(np.isin(doubled, (0, 1, 2, UNDEFINED))) or not np.allclose(
        doubled[doubled != UNDEFINED] / 2.0, values[doubled != UNDEFINED], rtol=0, atol=0
    ):
        raise ValueError(f"{name}: a discrete sub-score holds values outside 0, 0.5 and 1")
    return doubled.astype(np.uint8)


def decode(stored: np.ndarray, name: str) -> np.ndarray:
    """float64 values of a stored sub-score, NaN where undefined."""
    if name in CONTINUOUS:
        return stored.astype(np.float64)
    return np.where(stored == UNDEFINED, np.nan, stored / 2.0)


@dataclass(frozen=True)
class VocabJob:
    """What a worker needs: the scenes (a spec or a pickled source), the vocabulary file, the versions."""

    scenes: tuple[str, Any]
    vocab: str
    versions: tuple[str, ...]
    key: str  # the run's fingerprint digest
    traffic_agents: str = NON_REACTIVE


@lru_cache(maxsize=2)
def _opened(scenes: tuple[str, Any], vocab: str) -> tuple:
    return open_source(from_worker_ref(scenes)), check_vocabulary(np.load(vocab, allow_pickle=False))[0]


def score_chunk(indices: list[int], path: str, job: VocabJob) -> int:
    """Score the scenes `indices` into one chunk file, atomically; a scene that fails is named in
    `failed` and its rows stay undefined."""
    source, vocab = _opened(job.scenes, job.vocab)
    shape = (len(indices), len(vocab))
    arrays = {
        f"{v}_{name}": np.full(shape, np.nan, np.float32) if name in CONTINUOUS else np.full(shape, UNDEFINED, np.uint8)
        for v, name in columns(job.versions)
    }
    tokens, failed = [], []
    for row, index in enumerate(indices):
        token = source.token(index)
        tokens.append(token)
        try:
            cache = ScoringCache(source.scene(index))
            wanted = tuple(v for v in job.versions if v in cache.versions)
            if not wanted:
                raise ValueError(f"scene {token!r} scores {cache.versions[0]} only (asked for {job.versions})")
            scored = score_vocabulary(cache, vocab, wanted, traffic_agents=job.traffic_agents)
            for version, scores in scored.items():
                for name, values in scores.items():
                    arrays[f"{version}_{name}"][row] = encode(values, name)
        except Exception as error:  # one bad scene is named, its rows undefined; the chunk goes on
            failed.append(json.dumps({"token": token, "error": f"{type(error).__name__}: {error}"[:500]}))
    members = {"tokens": np.array(tokens), "failed": np.array(failed, dtype=str), **arrays}
    members["fingerprint"] = np.frombuffer(job.key.encode(), np.uint8)
    with atomic_path(path, suffix=".npz") as tmp:
        write_npz(tmp, members)
    return len(indices)


def _chunk_ok(path: Path, count: int, key: str) -> bool:
    try:
        with np.load(path, allow_pickle=False) as data:
            return data["fingerprint"].tobytes().decode() == key and len(data["tokens"]) == count
    except Exception:
        return False


def score_vocab(
    scenes: Any,
    vocab: str | Path,
    out: str | Path,
    versions: tuple[str, ...] = ("v1", "v2"),
    workers: int = 1,
    ray_address: str | None = None,
    limit: int | None = None,
    chunk: int = CHUNK_SCENES,
    overwrite: bool = False,
    progress: bool = True,
    traffic_agents: str = NON_REACTIVE,
) -> dict:
    """Score the vocabulary on every scene of `scenes` into the folder `out`; returns its manifest.
    `traffic_agents`: the v2 scores' traffic (v1 replays the logs)."""
    out, vocab = Path(out), Path(vocab)
    for name, value in (("workers", workers), ("chunk", chunk)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if not set(versions) <= {"v1", "v2"} or not versions:
        raise ValueError(f"versions must be v1 and / or v2, got {versions!r}")
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file: score-vocab writes a folder of chunks")
    check_traffic_agents(traffic_agents, versions[0] if len(versions) == 1 else None)
    trajectories, interval = _read_vocab(vocab)
    with output_lock(out):
        source = open_source(scenes, limit)
        if traffic_agents == REACTIVE and getattr(source, "pairs_frames_by_log", False):
            check_cache_lanes_available("traffic_agents")
        fingerprint = make_fingerprint(
            scenes=source_fingerprint(source),
            vocab={"sha256": hashlib.sha256(trajectories.tobytes()).hexdigest(), "shape": list(trajectories.shape)},
            versions=list(versions),
            chunk=chunk,
            scorer=SCORER_VERSION,
            format=FORMAT,
            **({"traffic_agents": traffic_agents} if traffic_agents != NON_REACTIVE else {}),
        )
        manifest_path = out / "manifest.json"
        if manifest_path.exists() and not overwrite:
            check_fingerprint(read_fingerprint(out), fingerprint, str(out), finished=True, same_code=True)
            return json.loads(manifest_path.read_text())
        claim_parts(out, fingerprint, overwrite)
        manifest_path.unlink(missing_ok=True)
        key = digest(fingerprint)
        count = len(source)
        chunks = [list(range(i, min(i + chunk, count))) for i in range(0, count, chunk)]
        paths = [out / f"chunk-{k:05d}.npz" for k in range(len(chunks))]
        todo = [k for k in range(len(chunks)) if not _chunk_ok(paths[k], len(chunks[k]), key)]
        job = VocabJob(worker_ref(scenes, "scene source"), str(vocab.resolve()), tuple(versions), key, traffic_agents)
        done = count - sum(len(chunks[k]) for k in todo)
        with tqdm(total=count, initial=done, unit="scene", desc="score-vocab", disable=not progress) as bar:
            if ray_address is not None:
                for finished in ray_tasks(ray_address, score_chunk, job, [(chunks[k], str(paths[k])) for k in todo]):
                    bar.update(finished)
            elif workers == 1 or len(todo) <= 1:
                for k in todo:
                    bar.update(score_chunk(chunks[k], str(paths[k]), job))
            else:
                with process_pool(min(workers, len(todo))) as pool:
                    jobs = [pool.submit(score_chunk, chunks[k], str(paths[k]), job) for k in todo]
                    for future in jobs:
                        bar.update(future.result())
        manifest = _manifest(paths, trajectories, interval, versions)
        write_json(manifest_path, manifest)
        return manifest


def _read_vocab(path: Path) -> tuple[np.ndarray, float]:
    try:
        array = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such vocabulary file") from None
    except (ValueError, OSError, EOFError) as error:
        raise ValueError(f"{path}: not a .npy array of trajectories [N, T, 3] ({error})") from None
    if not isinstance(array, np.ndarray):
        raise ValueError(f"{path}: expected one .npy array [N, T, 3], got an archive")
    return check_vocabulary(array, str(path))


def _manifest(paths: list[Path], trajectories: np.ndarray, interval: float, versions) -> dict:
    chunks, failed, start = [], [], 0
    for path in paths:
        with np.load(path, allow_pickle=False) as data:
            scenes = len(data["tokens"])
            failed += [json.loads(line) for line in data["failed"]]
        chunks.append({"file": path.name, "first": start, "scenes": scenes})
        start += scenes
    return {
        "format": FORMAT,
        "scenes": start,
        "vocabulary": {"size": len(trajectories), "poses": trajectories.shape[1], "interval_s": interval},
        "versions": list(versions),
        "encoding": {
            "continuous": sorted(CONTINUOUS),
            "discrete": "uint8: the value times 2 (0, 1, 2); 255 where undefined",
            "undefined": "NaN / 255: a version the scene does not score, EC without a previous frame, a failed scene",
        },
        "chunks": chunks,
        "failed": failed,
    }


class VocabScores:
    """A finished `score-vocab` folder, decoded on demand: `scores(token)` -> version -> name -> [N]."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        path = self.folder / "manifest.json"
        if not path.exists():
            raise FileNotFoundError(f"{self.folder}: no manifest.json (not a finished score-vocab output)")
        self.manifest = json.loads(path.read_text())
        if self.manifest.get("format") != FORMAT:
            raise ValueError(f"{self.folder}: format {self.manifest.get('format')!r}, this version reads {FORMAT!r}")
        self._where: dict[str, tuple[str, int]] = {}
        for chunk in self.manifest["chunks"]:
            with np.load(self.folder / chunk["file"], allow_pickle=False) as data:
                for row, token in enumerate(data["tokens"]):
                    self._where[str(token)] = (chunk["file"], row)

    @property
    def tokens(self) -> list[str]:
        return list(self._where)

    def scores(self, token: str) -> dict[str, dict[str, np.ndarray]]:
        if token not in self._where:
            raise KeyError(f"{self.folder}: no scores for scene {token!r}")
        file, row = self._where[token]
        with np.load(self.folder / file, allow_pickle=False) as data:
            return {
                v: {name: decode(data[f"{v}_{name}"][row], name) for name in score_names(v)}
                for v in self.manifest["versions"]
            }


def read_vocab_scores(folder: str | Path) -> VocabScores:
    return VocabScores(folder)


def _arguments(parser) -> None:
    add_scenes_argument(parser, default=None)
    parser.add_argument("--vocab", required=True, metavar="V.npy", help="trajectories [N, T, 3], ego frame, over 4 s")
    parser.add_argument("--out", required=True, metavar="DIR", help="the output folder (resumable)")
    parser.add_argument("--version", choices=("v1", "v2", "both"), default="both", help="PDMS (v1), EPDMS (v2) or both")
    parser.add_argument("--workers", type=positive_int, default=1, help="local worker processes")
    parser.add_argument("--ray", default=None, metavar="ADDRESS", help="run the chunks on a Ray cluster")
    parser.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes")
    parser.add_argument("--chunk", type=positive_int, default=CHUNK_SCENES, help="scenes per chunk file")
    parser.add_argument("--overwrite", action="store_true", help="start over where --out holds another run's chunks")
    add_traffic_agents_argument(parser)


def _run(args) -> int:
    versions = ("v1", "v2") if args.version == "both" else (args.version,)
    manifest = score_vocab(
        args.scenes,
        args.vocab,
        args.out,
        versions,
        args.workers,
        args.ray,
        args.limit,
        args.chunk,
        args.overwrite,
        traffic_agents=args.traffic_agents or NON_REACTIVE,
    )
    for failure in manifest["failed"][:10]:
        print(f"error: {failure['token']}: {failure['error']}", file=sys.stderr)
    print(f"scored {manifest['vocabulary']['size']} trajectories on {manifest['scenes']} scenes into {args.out}")
    return 1 if manifest["failed"] else 0


COMMAND = Command("score one trajectory vocabulary on every scene (every v1 / v2 sub-score)", _arguments, _run)
