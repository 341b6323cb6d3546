"""The scorer's sub-scores on 240 synthetic-val scenes x 64 frozen plans (v1 and v2), frozen before
the scorer was compiled: the differential test checks the current scorer against them.

Rewrite the file only when a score is meant to change (and bump SCORER_VERSION):
`python -m tests.scorer_frozen` from the repository root.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from navplan.core.atomic import atomic_path
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import V1_NAMES, V2_NAMES, score
from tests.frozen.synthetic_v1 import generate_scene  # the scenes the table was frozen on (split version 1)

FROZEN = Path(__file__).resolve().parents[1] / "fixtures" / "scorer_frozen" / "synthetic-val_240x64.npz"
SPLIT, SCENES, PLANS = "synthetic-val", 240, 64
CONTINUOUS = ("EP", "PDMS", "EPDMS")


def frozen_plans(scene, index: int, k: int = PLANS) -> np.ndarray:
    """The logged future stretched, bent and jittered: some plans collide, leave the road, cross
    lines, run lights or are uncomfortable, so every sub-score takes each of its values."""
    rng = np.random.default_rng(index)
    base = scene.human_future[:8]
    t = np.arange(1, 9)[None, :] / 8.0
    plans = np.repeat(base[None], k, axis=0)
    plans[..., 0] = base[None, :, 0] * rng.uniform(0.3, 1.6, (k, 1)) + rng.normal(0, 0.3, (k, 8))
    plans[..., 1] = base[None, :, 1] + rng.normal(0, 3.0, (k, 1)) * t**2
    plans[..., 2] = base[None, :, 2] + rng.normal(0, 0.15, (k, 1)) * t
    return plans


def score_table(scenes: int = SCENES) -> dict[str, np.ndarray]:
    """{"v1_NC": [scenes, 64], ...}: every sub-score of both versions (v2 with EC where the scene has
    a previous frame)."""
    out: dict[str, list] = {}
    for index in range(scenes):
        scene = generate_scene(SPLIT, index)
        cache = ScoringCache(scene)
        plans = frozen_plans(scene, index)
        for version, names in (("v1", V1_NAMES), ("v2", V2_NAMES)):
            previous = plans if version == "v2" and scene.previous_ego is not None else None
            scores = score(cache, plans, version, previous_plans=previous)
            for name in names:
                out.setdefault(f"{version}_{name}", []).append(getattr(scores, name))
    return {key: np.array(rows) for key, rows in out.items()}


def write_frozen(path: Path = FROZEN) -> None:
    table = score_table()
    packed = {
        key: values.astype(np.float32) if key.split("_", 1)[1] in CONTINUOUS else np.round(values * 2).astype(np.int8)
        for key, values in table.items()
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez_compressed(handle, **packed)


def load_frozen(path: Path = FROZEN) -> dict[str, np.ndarray]:
    """The frozen table with discrete sub-scores back in {0, 0.5, 1}."""
    with np.load(path) as data:
        return {
            key: data[key].astype(np.float64) if key.split("_", 1)[1] in CONTINUOUS else data[key] / 2.0
            for key in data.files
        }


if __name__ == "__main__":
    write_frozen()
    sys.exit(0)
