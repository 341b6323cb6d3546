"""Atomic, resumable checkpoints: model, optimiser, scheduler, EMA and counters in one file,
replaced in one step, so a run killed at any moment resumes from the last complete one."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from navplan.core.atomic import atomic_path


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    path = Path(path)
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(state, tmp)
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any] | None:
    """The checkpoint at `path`, or None if there is none yet."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # a checkpoint is written atomically, so this means a foreign or damaged file
        raise RuntimeError(f"{path}: unreadable checkpoint ({error}); delete it to start over") from None
