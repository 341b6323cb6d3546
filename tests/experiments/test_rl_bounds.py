"""The upper bounds beside RL's controls: the per-scene speed-scale oracle is never below the control or
the plans as made, the val choice is a grid scale, and the table is each bound's mean over seeds."""

import numpy as np
import torch

from navplan.rl.branch_training import SCALE_GRID
from navplan.rl.imitation import make_planner
from tests.conftest import TINY_HEAD

torch.set_num_threads(1)


def test_the_bounds_of_a_planner_on_a_few_scenes(tmp_path, monkeypatch):
    import experiments.rl_bounds as bounds

    monkeypatch.setattr(bounds, "VAL_SCENES", 4)
    monkeypatch.setattr(bounds, "SAMPLES", 2)
    make_planner("fast", "cpu", TINY_HEAD, False).save(tmp_path / "p")
    seed = bounds.bounds_of_seed(str(tmp_path / "p"), 6)
    il, control, oracle = (np.array(seed[k]) for k in ("il", "speed_scale_control", "speed_scale_oracle"))
    assert seed["val_scale"] in SCALE_GRID and len(seed["tags"]) == len(il) == 6
    assert np.all(oracle >= control - 1e-12) and np.all(oracle >= il - 1e-12)  # scale 1 is on the grid
    assert np.all((np.array(seed["best_of_16"]) >= 0) & (np.array(seed["best_of_16"]) <= 1))


def test_the_table_is_each_bounds_mean_and_spread_over_seeds():
    from experiments.rl_bounds import BOUNDS, per_tag

    seeds = [{"tags": [["a"], ["a", "b"], ["b"]], **{k: [0.5, 1.0, 0.0 + s] for k in BOUNDS}} for s in (0.0, 0.5)]
    table = per_tag(seeds)
    assert table["all"]["scenes"] == 3 and table["b"]["scenes"] == 2
    assert table["b"]["il"]["per_seed"] == [50.0, 75.0]
    assert table["b"]["il"]["mean"] == 62.5 and abs(table["b"]["il"]["spread"] - np.std([50, 75], ddof=1)) < 1e-9


def test_seed_pairs_are_the_best_of_two_seeds_and_their_decisive_share():
    from experiments.rl_bounds import seed_pairs

    seeds = [{"tags": [["a"], ["a"]], "il": [1.0, 0.5]}, {"tags": [["a"], ["a"]], "il": [0.5, 0.6]}]
    table = seed_pairs(seeds)
    assert table["a"]["best_of_2"] == 80.0 and table["a"]["single"] == 65.0
    assert table["a"]["decisive_share"] == 50.0  # the first scene differs by 0.5, the second by 0.1
