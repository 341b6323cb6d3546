"""`navplan build-store`: any scene source into one checksummed `.npz` scene store, with each scene's
scoring cache (PDM-Closed for v1 and v2) computed in worker processes.

Work is done in chunks written as part stores beside the output (`<out>.parts/`); a rerun after an
interruption keeps the finished parts, so nothing already computed is lost. The parts folder and
every part carry the run's fingerprint (the source's content, the limit, the scorer, the code), so
a rerun for another source or limit is refused (or starts over with `overwrite`) instead of mixing
scenes; the output is locked while it is written, and the workers die with their parent. The parts
are merged into the final file atomically and then removed.
"""

from __future__ import annotations

import os
import shutil
import sys
from functools import lru_cache
from pathlib import Path

from tqdm import tqdm

from navplan.core.fingerprint import (
    check_fingerprint,
    check_output_file,
    claim_parts,
    digest,
    make_fingerprint,
    output_lock,
)
from navplan.core.processes import process_pool
from navplan.data.scene import Scene
from navplan.data.scene_source import SceneSource, source_fingerprint
from navplan.evaluation.cli.commands import SCENES_HELP, Command, positive_int
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import SCORER_VERSION
from navplan.sources.catalog import open_source
from navplan.sources.store import StoreError, load_store_entries, store_metadata, write_store

CHUNK = 50


VERSIONS = ("v1", "v2")


@lru_cache(maxsize=2)
def _worker_source(spec: str, limit: int | None) -> SceneSource:
    """A worker's source, opened once for all its parts (each build's workers are new processes)."""
    return open_source(spec, limit)


def scoring_caches(scene: Scene, versions: tuple[str, ...] = VERSIONS) -> dict:
    """PDM-Closed's poses per version the scene scores (a metric cache's scene: its own, as cached)."""
    cache = ScoringCache(scene)
    return {f"pdm_closed_{v}": cache.pdm_closed_poses(v) for v in versions if v in cache.versions}


def _build_part(
    source: SceneSource, indices: list[int], path: str, fingerprint_digest: str, versions: tuple[str, ...] = VERSIONS
) -> int:
    """One part store; a scene that cannot be read or planned is left out and named in the part's `failed`."""
    scenes, caches, failed = [], [], []
    for index in indices:
        try:
            scene = source.scene(index)
            caches.append(scoring_caches(scene, versions))
            scenes.append(scene)
        except Exception as error:  # one bad scene is named, and the rest of the store is built
            failed.append({"index": index, "error": f"{type(error).__name__}: {error}"})
    write_store(
        scenes, path, metadata={"indices": indices, "fingerprint": fingerprint_digest, "failed": failed}, caches=caches
    )
    return len(indices)


def _build_part_in_worker(
    spec: str,
    limit: int | None,
    indices: list[int],
    path: str,
    fingerprint_digest: str,
    versions: tuple[str, ...] = VERSIONS,
) -> int:
    return _build_part(_worker_source(spec, limit), indices, path, fingerprint_digest, versions)


def build_store(
    spec: str,
    out: str | Path,
    limit: int | None = None,
    workers: int | None = None,
    progress: bool = True,
    overwrite: bool = False,
    versions: tuple[str, ...] = VERSIONS,
    same_code: bool = True,
) -> Path:
    """`versions`: whose PDM-Closed each scene's stored cache holds (one a store's readers never
    score is computed when a scene is first scored instead). A finished store of the same inputs
    made by other code is refused unless not `same_code` (its inputs name the split and scorer
    versions: outputs made from it stay valid across commits)."""
    out = Path(out)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if not versions or set(versions) - set(VERSIONS):
        raise ValueError(f"versions must be a non-empty subset of {VERSIONS}, got {versions!r}")
    versions = tuple(v for v in VERSIONS if v in versions)
    out = check_output_file(out, ".npz", "a scene store")
    with output_lock(out):
        source = open_source(str(spec), limit)
        fingerprint = make_fingerprint(
            scenes=source_fingerprint(source), limit=limit, scorer=SCORER_VERSION, cached_versions=list(versions)
        )
        if out.exists() and not overwrite:
            try:
                recorded = store_metadata(out).get("fingerprint")
            except StoreError:
                recorded = None
            check_fingerprint(recorded, fingerprint, str(out), finished=True, same_code=same_code)
            return out
        parts_dir = out.with_name(out.name + ".parts")
        claim_parts(parts_dir, fingerprint, overwrite)
        key = digest(fingerprint)
        chunks = [list(range(i, min(i + CHUNK, len(source)))) for i in range(0, len(source), CHUNK)]
        paths = [parts_dir / f"part-{k:05d}.npz" for k in range(len(chunks))]
        todo = [k for k, path in enumerate(paths) if not _part_done(path, chunks[k], key)]
        workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
        with tqdm(
            total=len(source),
            initial=len(source) - sum(len(chunks[k]) for k in todo),
            desc=f"store {source.name}",
            disable=not progress,
        ) as bar:
            if workers == 1:
                for k in todo:
                    bar.update(_build_part(source, chunks[k], str(paths[k]), key, versions))
            else:
                with process_pool(workers) as pool:
                    futures = [
                        pool.submit(_build_part_in_worker, str(spec), limit, chunks[k], str(paths[k]), key, versions)
                        for k in todo
                    ]
                    for future in futures:
                        bar.update(future.result())
        scenes, caches, failed = [], [], []
        for path in paths:
            part_scenes, part_caches = load_store_entries(path)
            scenes += part_scenes
            caches += part_caches
            failed += store_metadata(path).get("failed", [])
        if not scenes:
            raise ValueError(
                f"{spec}: none of its {len(source)} scenes could be built; the first: scene "
                f"{failed[0]['index']}: {failed[0]['error']}"
            )
        write_store(
            scenes,
            out,
            metadata={"source": source.name, "count": len(scenes), "failed": failed, "fingerprint": fingerprint},
            caches=caches,
        )
        shutil.rmtree(parts_dir)
        return out


def _part_done(path: Path, indices: list[int], fingerprint_digest: str) -> bool:
    if not path.exists():
        return False
    try:
        metadata = store_metadata(path)
        return metadata.get("indices") == indices and metadata.get("fingerprint") == fingerprint_digest
    except StoreError:
        return False  # a part cut short by the interruption is redone


def run_build_store(
    scenes: str, out: str, limit: int | None = None, workers: int | None = None, overwrite: bool = False
) -> int:
    path = build_store(scenes, out, limit, workers, overwrite=overwrite)
    metadata = store_metadata(path)
    failed = metadata.get("failed", [])
    for failure in failed:
        print(f"scene {failure['index']} left out: {failure['error']}", file=sys.stderr)
    print(
        f"wrote {metadata['count']} scenes with their scoring caches to {path}"
        + (f"; {len(failed)} could not be built" if failed else "")
    )
    return 1 if failed else 0


def _arguments(parser) -> None:
    parser.add_argument("scenes", metavar="SPEC", help=SCENES_HELP)
    parser.add_argument("--out", required=True, help="store path (.npz)")
    parser.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes")
    parser.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: one per core)")
    parser.add_argument(
        "--overwrite", action="store_true", help="start over where --out holds another source's store or parts"
    )


COMMAND = Command(
    "write scenes to one checksummed .npz scene store",
    _arguments,
    lambda args: run_build_store(args.scenes, args.out, args.limit, args.workers, args.overwrite),
)
