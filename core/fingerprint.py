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

import dataclasses
import functools
import hashlib
import inspect
import json
import math
import subprocess
import types
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from filelock import FileLock, Timeout

from navplan.core.atomic import write_json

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
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


def feed_array(hasher, array) -> None:
    """Add an array's dtype, shape and bytes to a running hash."""
    array = np.ascontiguousarray(array)
    hasher.update(f"array{array.dtype.str}{array.shape}".encode())
    hasher.update(array.tobytes())


def array_digest(array) -> str:
    hasher = hashlib.sha256()
    feed_array(hasher, array)
    return hasher.hexdigest()


def weights_digest(state: dict) -> str:
    """SHA-256 over a state dict's tensors (name, dtype, shape, bytes), in name order."""
    hasher = hashlib.sha256()
    for key in sorted(state):
        hasher.update(key.encode())
        feed_array(hasher, state[key].detach().cpu().numpy())
    return hasher.hexdigest()


def code_digest(code: types.CodeType) -> str:
    """SHA-256 of a code object's bytecode, names and constants, nested code objects (lambdas,
    comprehensions, inner functions) by their own digest: the same source gives the same digest in
    every process (a constant's repr would hold its memory address)."""
    hasher = hashlib.sha256(code.co_code)
    hasher.update(repr((code.co_names, code.co_varnames, code.co_freevars)).encode())
    for constant in code.co_consts:
        hasher.update(
            code_digest(constant).encode() if isinstance(constant, types.CodeType) else repr(constant).encode()
        )
    return hasher.hexdigest()


def _is_users(kind: type) -> bool:
    """A class of the user's (navplan's own code is named by `code_identity`, Python's by its version)."""
    module = getattr(kind, "__module__", "") or ""
    return not (
        module == "builtins" or module.startswith(("navplan.", "abc", "typing", "collections", "torch.", "numpy"))
    )


def class_code_digest(kind: type) -> str:
    """SHA-256 of the code of every function a class and its bases (the user's, not navplan's)
    define, and of their other class attributes: an edited `plan()` or `fraction = 0.8` is another policy."""
    hasher = hashlib.sha256()
    for klass in kind.__mro__:
        if not _is_users(klass):
            continue
        for name, attribute in sorted(vars(klass).items()):
            function = getattr(attribute, "__func__", attribute)
            function = getattr(function, "fget", function)
            if isinstance(function, types.FunctionType):
                hasher.update(f"{klass.__qualname__}.{name}".encode() + code_digest(function.__code__).encode())
            elif not (name.startswith("__") and name.endswith("__")) and not isinstance(attribute, type):
                value = json.dumps(canonical(object_fingerprint(attribute, 2)), sort_keys=True)
                hasher.update(f"{klass.__qualname__}.{name}=".encode() + value.encode())
    return hasher.hexdigest()


def object_fingerprint(value: Any, depth: int = 0) -> Any:
    """A JSON-able digest of an object's state: arrays, tensors and torch modules by the hash of
    their bytes, functions by their code, defaults and closure, bound methods with their object,
    objects with a `fingerprint()` by it, other objects by their class (its code where it is the
    user's) and attributes, 4 levels deep. Global variables a function reads are not followed."""
    if depth > 0 and callable(getattr(value, "fingerprint", None)) and not isinstance(value, type):
        return value.fingerprint()
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.ndarray):
        return {"array_sha256": array_digest(value)}
    if callable(getattr(value, "state_dict", None)):  # a torch module (or anything with a state dict)
        return {
            "class": qualified_name(type(value)),
            "config": object_fingerprint(getattr(value, "config", None), depth + 1),
            "weights_sha256": weights_digest(value.state_dict()),
        }
    if callable(getattr(value, "detach", None)) and callable(getattr(value, "numpy", None)):  # a tensor
        return {"tensor_sha256": array_digest(value.detach().cpu().numpy())}
    if isinstance(value, dict):
        return {str(k): object_fingerprint(v, depth + 1) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [object_fingerprint(v, depth + 1) for v in value]
    if isinstance(value, (set, frozenset)):
        return sorted(json.dumps(canonical(object_fingerprint(v, depth + 1))) for v in value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            "class": qualified_name(type(value)),
            **{f.name: object_fingerprint(getattr(value, f.name), depth + 1) for f in dataclasses.fields(value)},
        }
    if isinstance(value, functools.partial):
        return {
            "partial": object_fingerprint(value.func, depth + 1),
            "args": object_fingerprint(value.args, depth + 1),
            "keywords": object_fingerprint(value.keywords, depth + 1),
        }
    if inspect.ismethod(value):
        return {
            "method": object_fingerprint(value.__func__, depth + 1),
            "self": object_fingerprint(value.__self__, depth + 1),
        }
    if isinstance(value, types.FunctionType):
        closure = [cell.cell_contents for cell in value.__closure__ or ()]
        return {
            "function": f"{value.__module__}.{value.__qualname__}",
            "code_sha256": code_digest(value.__code__),
            "defaults": object_fingerprint(value.__defaults__, depth + 1),
            "kwdefaults": object_fingerprint(value.__kwdefaults__, depth + 1),
            "closure": object_fingerprint(closure, depth + 1),
        }
    if isinstance(value, type):
        return {
            "class": qualified_name(value),
            **({"code_sha256": class_code_digest(value)} if _is_users(value) else {}),
        }
    if depth < 4 and hasattr(value, "__dict__"):
        return {**object_fingerprint(type(value), depth + 1), "state": object_fingerprint(vars(value), depth + 1)}
    return qualified_name(type(value))


def qualified_name(kind: type) -> str:
    """`package.module.Class`: how a fingerprint names a class."""
    return f"{kind.__module__}.{kind.__qualname__}"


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


SOURCE_FOLDERS = ("core", "data", "scoring", "sources", "envs", "policies", "rl", "selection", "evaluation")


@lru_cache(maxsize=1)
def code_identity() -> dict:
    """The package version and, where navplan runs from its own git checkout (an editable
    install), the commit, with `+dirty.<digest of the uncommitted changes>` when its source differs
    from the commit; None for an installed wheel (whatever repository it sits in)."""
    try:
        version = metadata.version("navplan")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return {"navplan": version, "commit": _git_commit(Path(__file__).resolve().parents[1])}


def _git_commit(root: Path) -> str | None:
    """The commit of `root` if `root` is navplan's own checkout (its pyproject names navplan)."""
    try:
        if 'name = "navplan"' not in (root / "pyproject.toml").read_text():
            return None

        def git(*args: str) -> str:
            return subprocess.run(
                ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10, check=True
            ).stdout

        if Path(git("rev-parse", "--show-toplevel").strip()).resolve() != root:
            return None
        head = git("rev-parse", "HEAD").strip()
        changed = git("diff", "HEAD", "--binary", "--", "pyproject.toml", *SOURCE_FOLDERS)
        untracked = git("ls-files", "--others", "--exclude-standard", "--", *SOURCE_FOLDERS).split()
        if not changed and not untracked:
            return head
        hasher = hashlib.sha256(changed.encode())
        for name in sorted(untracked):
            hasher.update(name.encode() + (root / name).read_bytes())
        return f"{head}+dirty.{hasher.hexdigest()[:12]}"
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


def check_fingerprint(
    recorded: dict | None, wanted: dict, where: str, finished: bool, same_code: bool | None = None
) -> None:
    """Raise `FingerprintMismatch` unless the recorded work may be kept: the same inputs, and, where
    `same_code` (by default: for unfinished work that this run would continue), the same code and
    execution too, so a resumed run ends bit-identical to an uninterrupted one and a derived output
    of older code is not handed back as this code's."""
    if recorded is None:
        raise FingerprintMismatch(
            f"{where}: holds work without a fingerprint (made before fingerprints, or not by navplan); "
            "pass --overwrite (overwrite=True) to start over"
        )
    problems = differences(recorded.get("inputs", {}), wanted["inputs"], "inputs.")
    if (not finished) if same_code is None else same_code:
        problems += differences(recorded.get("code", {}), wanted["code"], "code.")
        problems += differences(recorded.get("execution", {}), wanted.get("execution", {}), "execution.")
    if problems:
        state = "finished" if finished else "unfinished"
        raise FingerprintMismatch(
            f"{where}: holds {state} work of another run:\n  "
            + "\n  ".join(problems)
            + "\npass --overwrite (overwrite=True) to start over, or write to another output"
        )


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


def claim_parts(folder: str | Path, fingerprint: dict, overwrite: bool) -> None:
    """Make `folder` the parts folder of this run: another run's parts are refused (or, with
    `overwrite`, removed); the fingerprint is recorded for the next resume."""
    import shutil

    folder = Path(folder)
    if folder.exists():
        if overwrite:
            shutil.rmtree(folder)
        else:
            check_fingerprint(read_fingerprint(folder), fingerprint, str(folder), finished=False)
    folder.mkdir(parents=True, exist_ok=True)
    write_fingerprint(folder, fingerprint)


def check_output_file(path: str | Path, suffix: str, what: str) -> Path:
    """`path` as an output file of `suffix`, or a ValueError that says why it cannot be one (a folder
    there, another suffix); `output_lock` then says where the place cannot be written."""
    path = Path(path)
    if path.suffix != suffix:
        raise ValueError(f"out must be a {suffix} path ({what}), got {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"out {str(path)!r} is a folder: {what} is one file; name a file inside or beside it")
    return path


@contextmanager
def output_lock(path: str | Path) -> Iterator[None]:
    """Hold an exclusive OS-level lock on `<path>.lock` while the block writes `path`; raise
    `OutputLocked` at once if another live process holds it, a ValueError saying why where the place
    cannot be written at all. The lock file stays (removing it would let a third process lock a new
    file while a second still holds the old one)."""
    path = Path(path)
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ValueError(f"{path}: cannot write it, {blocking} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"{path}: cannot create its folder {path.parent} ({error.strerror})") from None
    lock = FileLock(str(path) + ".lock", timeout=0)
    try:
        lock.acquire()
    except PermissionError as error:
        raise ValueError(f"{path}: cannot write in {path.parent} ({error.strerror or error})") from None
    except Timeout:
        raise OutputLocked(
            f"{path}: another run is writing it (lock {path}.lock held); wait for it or write elsewhere"
        ) from None
    try:
        yield
    finally:
        lock.release()
