"""Shared fixtures: the reference vectors and the real Argoverse 2 logs, both in the repository
(`tests/fixtures/`, not installed), so a fresh clone tests itself with nothing beside it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "fixtures"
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

    from navplan.data.json_scene import load_json_scene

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


TINY_HEAD = {"width": 32, "depth": 2, "heads": 2, "mlp_hidden": 32}
"""The DiT head of the tests' planners: small enough to train in seconds."""


def tiny_il_config(out):
    """Imitation for six steps on 24 scenes: the planner every RL and selection test starts from."""
    from navplan.rl.imitation import ILConfig

    return ILConfig(
        branch="fast",
        head_overrides=TINY_HEAD,
        train_limit=24,
        val_limit=8,
        steps=6,
        batch_size=8,
        eval_every=6,
        out=str(out),
        progress=False,
        threads=1,
    )


def tiny_rl_config(il_planner, out, **changes):
    """An RL run of one step (two scenes of four plans each, on eight scenes) from `il_planner`, written
    to `out`; `changes` are the fields a test is about."""
    from navplan.rl.refine import RLConfig

    fields = {
        "init": str(il_planner),
        "steps": 1,
        "scenes_per_step": 2,
        "group_size": 4,
        "scene_limit": 8,
        "val_limit": 4,
        "eval_every": 1,
        "out": str(out),
        "progress": False,
        "threads": 1,
    }
    return RLConfig(**(fields | changes))


@pytest.fixture(scope="session")
def il_planner(tmp_path_factory):
    """A tiny IL planner's best checkpoint, trained once per test process."""
    from navplan.rl.imitation import train_il

    out = tmp_path_factory.mktemp("il")
    train_il(tiny_il_config(out))
    return out / "best"


FEATURES_DIM = 24


@pytest.fixture(scope="session")
def batch(tmp_path_factory):
    """Three observations of NavsimPlan-v0 with the BEV raster and a user's feature file (`FEATURES_DIM`
    wide): what every backbone and the DiT head plan from in the policy tests."""
    import gymnasium as gym
    import numpy as np

    import navplan.envs  # noqa: F401  (registers the envs)
    from navplan.core.feature_cache import write_features
    from navplan.policies.base import stack_observations

    path = tmp_path_factory.mktemp("features") / "vlm.npz"
    tokens = [f"synthetic-train-{i:05d}" for i in range(3)]
    write_features(path, tokens, np.random.default_rng(0).normal(size=(3, 6, FEATURES_DIM)).astype(np.float32))
    env = gym.make(
        "NavsimPlan-v0", config={"scene_limit": 3, "observation": {"bev": True, "features_path": str(path)}}
    ).unwrapped
    obs = [env.reset(options={"scene_index": i})[0] for i in range(3)]
    return stack_observations(obs)
