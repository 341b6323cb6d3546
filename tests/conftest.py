"""Shared fixtures: the reference vectors and the real Argoverse 2 logs, both in the repository
(`tests/data/`, not installed), so a fresh clone tests itself with nothing beside it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"
VECTORS = DATA / "vectors"
AV2_ROOT = DATA / "argoverse2"
AV2_LOGS = AV2_ROOT / "sensor_logs"
METRIC_CACHES = DATA / "navsim_metric_cache"  # NAVSIM's own caches of the vectors, and its scores from them
TWO_STAGE = DATA / "navsim_two_stage"
# highway-env scenes are generated once and cached; tests share one cache outside the repository
os.environ.setdefault("NAVPLAN_CACHE_DIR", str(Path(tempfile.gettempdir()) / "navplan-test-cache"))


def vector_files() -> list[Path]:
    files = sorted(VECTORS.glob("*.json")) + sorted((VECTORS / "av2").glob("*.json"))
    files = [f for f in files if not f.name.endswith(".official.json")]
    assert len(files) == 40, f"expected the 40 reference scenes under {VECTORS}, found {len(files)}"
    return files


def vector_file(name: str) -> Path:
    """The reference scene file of a scene name (generated or Argoverse 2)."""
    path = VECTORS / f"{name}.json"
    return path if path.exists() else VECTORS / "av2" / f"{name}.json"


def vector_candidates(name: str):
    """(scene, candidate plans [K, 8, 3], their previous-frame plans or None) of a reference scene."""
    import numpy as np

    from navplan.envs.data.json_scene import load_json_scene

    item = load_json_scene(vector_file(name))
    plans = np.stack([c.poses for c in item.candidates])
    previous = None
    if all(c.previous_poses is not None for c in item.candidates) and item.scene.previous_ego is not None:
        previous = np.stack([c.previous_poses for c in item.candidates])
    return item.scene, plans, previous


# tensordict and torchrl attach a logging handler to the stderr of the moment they are first imported;
# imported inside a test that captures output, it would write to a closed stream in every later test
for _module in ("tensordict", "torchrl"):
    try:
        __import__(_module)
    except ImportError:  # the RL extras are optional
        pass
