"""Precomputed per-scene features (a VLM's hidden states, any encoder's tokens), read by scene token.

File format: an `.npz` (no pickles) with `tokens` [S] (unicode strings) and `features` [S, L, d]
float arrays, or a `.safetensors` file with one [L, d] tensor per scene token (needs safetensors).
The env only reads them; producing them (running InternVL, Qwen-VL, ...) happens elsewhere.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from navplan.core.atomic import atomic_path


class FeatureFile:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"feature file {self.path} does not exist")
        if self.path.suffix == ".safetensors":
            from safetensors.numpy import load_file

            table = load_file(str(self.path))
            self._rows = {token: np.asarray(value, dtype=np.float32) for token, value in table.items()}
        else:
            with np.load(self.path, allow_pickle=False) as data:
                if "tokens" not in data or "features" not in data:
                    raise ValueError(f"feature file {self.path} needs arrays 'tokens' [S] and 'features' [S, L, d]")
                tokens, features = data["tokens"], np.asarray(data["features"], dtype=np.float32)
            if features.ndim != 3 or len(tokens) != len(features):
                raise ValueError(
                    f"feature file {self.path}: features must be [S, L, d] with S = len(tokens), got {features.shape}"
                )
            self._rows = {str(token): features[i] for i, token in enumerate(tokens)}
        shapes = {row.shape for row in self._rows.values()}
        if len(shapes) != 1:
            raise ValueError(f"feature file {self.path}: every scene needs the same [L, d], got {sorted(shapes)}")
        self.shape = shapes.pop()

    def __getitem__(self, token: str) -> np.ndarray:
        try:
            return self._rows[token]
        except KeyError:
            raise KeyError(f"feature file {self.path} has no features for scene token {token!r}") from None


@lru_cache(maxsize=8)
def open_features(path: str) -> FeatureFile:
    return FeatureFile(path)


def write_features(path: str | Path, tokens: list[str], features: np.ndarray) -> None:
    """Write an `.npz` feature file (atomically) from tokens [S] and features [S, L, d]."""
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, tokens=np.array(tokens, dtype=str), features=np.asarray(features, dtype=np.float32))
