"""What produced an output, and who is writing it: fingerprints and locks for resumable work.

Every resumable output (benchmark parts, scene-store parts, training runs) records a fingerprint:
its inputs (policy, scenes, limit, config, scorer and split versions) and the code that made it
(package version, git commit). A rerun resumes only work of the same fingerprint; any other is
refused with the differences named, or cleared with `overwrite`. Work left unfinished is resumed
only by the same code, so no output mixes parts of two versions. An output path is locked with an
OS-level lock while it is written, so two runs never write one path and a killed run never blocks
the next (the kernel drops its lock).
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
from contextlib import contextmanager
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator

from filelock import FileLock, Timeout

from navplan.envs.atomic import write_json

FINGERPRINT_FILE = "fingerprint.json"


class FingerprintMismatch(ValueError):
    """An output holds work of another fingerprint than the run asked for; the message names both."""


class OutputLocked(RuntimeError):
    """Another run is writing the same output path."""


def canonical(value: Any) -> Any:
    """`value` as plain JSON types, in a form that compares and hashes the same every run."""
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in sorted(value.items(), key=lambda item: str(item[0]))}
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


def digest(value: Any) -> str:
    """SHA-256 of `value`'s canonical JSON."""
    return hashlib.sha256(json.dumps(canonical(value), sort_keys=True).encode()).hexdigest()


def file_digest(path: str | Path | None) -> str | None:
    """SHA-256 of a file's bytes (a config that names a file is only as fixed as that file); None for None."""
    if path is None:
        return None
    hasher = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            hasher.update(block)
    return hasher.hexdigest()


@lru_cache(maxsize=1)
def code_identity() -> dict:
    """The package version and, where it runs from a git checkout, the commit (with `+dirty` when
    tracked files differ from it); `None` for an installed wheel."""
    try:
        version = metadata.version("navplan")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return {"navplan": version, "commit": _git_commit(Path(__file__).resolve().parents[1])}


def _git_commit(folder: Path) -> str | None:
    try:
        head = subprocess.run(["git", "-C", str(folder), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(folder), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10).stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def make_fingerprint(execution: dict | None = None, **inputs: Any) -> dict:
    """{"inputs": what the output is of, "code": what made it, "execution": how (e.g. thread counts,
    which change floats in the last bits but not what is computed)}."""
    return {"inputs": canonical(inputs), "code": code_identity(), "execution": canonical(execution or {})}


def differences(theirs: dict, ours: dict, prefix: str = "") -> list[str]:
    """Human-readable differences between two fingerprints ("inputs.limit: 50 != 24")."""
    out = []
    for key in sorted(set(theirs) | set(ours)):
        a, b = theirs.get(key, "<absent>"), ours.get(key, "<absent>")
        name = f"{prefix}{key}"
        if isinstance(a, dict) and isinstance(b, dict):
            out += differences(a, b, name + ".")
        elif a != b:
            out.append(f"{name}: {_short(a)} (there) != {_short(b)} (this run)")
    return out


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 120 else text[:117] + "..."


def check_fingerprint(recorded: dict | None, wanted: dict, where: str, finished: bool) -> None:
    """Raise `FingerprintMismatch` unless the recorded work may be kept: the same inputs, and, for
    unfinished work that this run would continue, the same code and execution too (a resumed run
    ends bit-identical to an uninterrupted one)."""
    if recorded is None:
        raise FingerprintMismatch(f"{where}: holds work without a fingerprint (made before fingerprints, or not by navplan); "
                                  "pass --overwrite (overwrite=True) to start over")
    problems = differences(recorded.get("inputs", {}), wanted["inputs"], "inputs.")
    if not finished:
        problems += differences(recorded.get("code", {}), wanted["code"], "code.")
        problems += differences(recorded.get("execution", {}), wanted.get("execution", {}), "execution.")
    if problems:
        state = "finished" if finished else "unfinished"
        raise FingerprintMismatch(f"{where}: holds {state} work of another run:\n  " + "\n  ".join(problems) +
                                  "\npass --overwrite (overwrite=True) to start over, or write to another output")


def read_fingerprint(folder: str | Path) -> dict | None:
    path = Path(folder) / FINGERPRINT_FILE
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError:
        return None


def write_fingerprint(folder: str | Path, fingerprint: dict) -> None:
    write_json(Path(folder) / FINGERPRINT_FILE, fingerprint)


def start_over_if_foreign(run, *args, **kwargs):
    """`run(*args, **kwargs)`, and where its output holds another run's work, `run(..., overwrite=True)`:
    for a pipeline that owns its work folder (a full demo after a quick one in the same folder)."""
    try:
        return run(*args, **kwargs)
    except FingerprintMismatch:
        return run(*args, overwrite=True, **kwargs)


@contextmanager
def output_lock(path: str | Path) -> Iterator[None]:
    """Hold an exclusive OS-level lock on `<path>.lock` while the block writes `path`; raise
    `OutputLocked` at once if another live process holds it. The lock file stays (removing it would
    let a third process lock a new file while a second still holds the old one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(path) + ".lock", timeout=0)
    try:
        lock.acquire()
    except Timeout:
        raise OutputLocked(f"{path}: another run is writing it (lock {path}.lock held); wait for it or write elsewhere") from None
    try:
        yield
    finally:
        lock.release()
