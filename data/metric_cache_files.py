"""NAVSIM metric caches as a scene source: a cache folder, its metadata index, one file or a list.

NAVSIM's `run_metric_caching.py` writes `<root>/<log_name>/<scenario_type>/<token>/metric_cache.pkl`
and indexes them in `<root>/metadata/*_metadata_node_*.csv` (a `file_name` column, paths absolute or
relative to the folder the root lies in, as `MetricCacheLoader` reads them). A folder with that index
is read from it (no walk over a 100k-file tree); without one, its `metric_cache.pkl` files are found
by walking it. Each cache is read when its scene is drawn, so a bad file fails its own scene, by
name, and the others are still read.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

from navplan.core.fingerprint import digest
from navplan.data.metric_cache import (
    CACHE_FILE,
    MetricCacheError,
    cache_root_relative,
    cache_token,
    read_metric_cache,
)
from navplan.data.scene import Scene
from navplan.data.scene_source import indexed

XZ_MAGIC = b"\xfd7zXZ\x00"
METADATA_GLOB = "metadata/*_metadata_node_*.csv"


def is_metric_cache_file(path: Path) -> bool:
    """A `.pkl` that is an lzma (.xz) stream, as NAVSIM writes metric caches (its logs are plain pickles)."""
    if path.name == CACHE_FILE:
        return True
    try:
        with path.open("rb") as handle:
            return path.suffix == ".pkl" and handle.read(len(XZ_MAGIC)) == XZ_MAGIC
    except OSError:
        return False


def is_metric_cache_spec(path: Path) -> bool:
    """Whether a path names metric caches: a cache file, a metadata CSV, or a folder holding either."""
    if path.is_file():
        return is_metric_cache_file(path) or (path.suffix == ".csv" and _is_index(path))
    if path.is_dir():
        for pattern in (METADATA_GLOB, CACHE_FILE, f"*/{CACHE_FILE}", f"*/*/{CACHE_FILE}", f"*/*/*/{CACHE_FILE}"):
            if next(path.glob(pattern), None) is not None:  # the index, or NAVSIM's layout from any of its levels
                return True
        return next(path.rglob(CACHE_FILE), None) is not None
    return False


def _is_index(path: Path) -> bool:
    try:
        with path.open(newline="") as handle:
            return next(csv.reader(handle), []) == ["file_name"]
    except (OSError, UnicodeDecodeError, csv.Error):
        return False


def find_metric_caches(path: str | Path) -> list[Path]:
    """The cache files a spec names, in the index's order (or sorted, found by walking the folder)."""
    path = Path(path)
    if path.is_file() and path.suffix == ".csv":
        return _read_index(path, path.parent.parent)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise MetricCacheError(f"{path}: no such metric cache file or folder")
    indices = sorted(path.glob(METADATA_GLOB))
    if indices:
        files = list(dict.fromkeys(f for index in indices for f in _read_index(index, path)))
        if not files:
            raise MetricCacheError(f"{path}: its metadata index ({indices[0].name}) lists no metric cache files")
        return files
    files = sorted(path.rglob(CACHE_FILE))
    if not files:
        raise MetricCacheError(f"{path}: no {CACHE_FILE} in this folder or below it, and no {METADATA_GLOB} index")
    return files


def _read_index(index: Path, root: Path) -> list[Path]:
    """The `file_name` rows of one NAVSIM metadata CSV, resolved against the cache root."""
    try:
        with index.open(newline="") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise MetricCacheError(f"{index}: unreadable metadata index ({error})") from None
    if not rows or rows[0] != ["file_name"]:
        raise MetricCacheError(f"{index}: a NAVSIM metadata index starts with the header 'file_name'")
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != 1 or not row[0].strip():
            raise MetricCacheError(f"{index}: line {line}: expected one file name, got {row!r}")
    return [cache_root_relative(row[0], root) for row in rows[1:]]


class MetricCacheFiles:
    """Metric cache files as a scene source: tokens are the cache folders' names (NAVSIM's tokens, as
    its `MetricCacheLoader` reads them). A cache does not name the frame before it: a benchmark pairs
    frames by their log and time, as NAVSIM's one-stage run does (`pairs_frames_by_log`)."""

    pairs_frames_by_log = True

    def __init__(self, files: Sequence[Path], name: str):
        if not files:
            raise MetricCacheError(f"scenes {name!r}: no metric cache files")
        self.files, self.name = [Path(f) for f in files], name
        self._index: dict[str, int] = {}
        for i, f in enumerate(self.files):
            token = cache_token(f)
            if token in self._index:
                raise MetricCacheError(
                    f"scenes {name!r}: token {token!r} is cached twice ({self.files[self._index[token]]} and {f})"
                )
            self._index[token] = i

    def __len__(self) -> int:
        return len(self.files)

    def token(self, index: int) -> str:
        return cache_token(self.files[index])

    def scene(self, index: int) -> Scene:
        return read_metric_cache(self.files[index])

    def index_of(self, token: str) -> int:
        return indexed(self._index, token, self.name)

    def first(self, limit: int) -> MetricCacheFiles:
        """The first `limit` caches as a source of their own (its fingerprint names only those)."""
        return MetricCacheFiles(self.files[:limit], self.name)

    def fingerprint(self) -> dict:
        """The caches, by token, path, size and modification time: a navtrain cache holds ~10 GB, too
        much to hash at the start of every run; an edited or replaced file changes its size or time."""
        try:
            stats = [(self.token(i), str(f), *_stat(f)) for i, f in enumerate(self.files)]
        except OSError as error:
            raise MetricCacheError(f"scenes {self.name!r}: a cache file is unreadable ({error})") from None
        return {"kind": "metric_cache", "name": self.name, "scenes": len(self), "files_sha256": digest(stats)}


def open_metric_caches(specs: Sequence[str | Path], name: str | None = None) -> MetricCacheFiles:
    """One source over the caches of several specs (folders, indices, files), in order."""
    files = [f for spec in specs for f in find_metric_caches(spec)]
    return MetricCacheFiles(files, name or "+".join(Path(s).name for s in specs))


def _stat(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_size, stat.st_mtime_ns
