"""Atomic file writes: a crash mid-write never leaves a half-written file where a good one was."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside `path`; when the block succeeds it replaces `path` in one step."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(handle)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; the result is an ordinary file
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def strict_json(value):
    """`value` with NaN and +-inf floats as None, so it is strict JSON (`null`) that every reader
    parses; numpy scalars become Python numbers."""
    if isinstance(value, float) or (
        hasattr(value, "dtype") and getattr(value, "shape", None) == () and value.dtype.kind == "f"
    ):
        return float(value) if math.isfinite(value) else None
    if hasattr(value, "dtype") and getattr(value, "shape", None) == ():
        return value.item()
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def write_json(path: str | os.PathLike, value, **dumps):
    """`value` as strict JSON at `path` (NaN and inf as null), atomically (a run's summary or config
    survives a kill mid-write); returns what was written, as a reader will get it back."""
    value = strict_json(value)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(value, indent=1, allow_nan=False, **dumps))
    return value
