"""The RQ2 behaviour study: wins counted over seeds, plans described."""

from __future__ import annotations

from tests.conftest import TINY_HEAD


def test_behavior_study_counts_wins_over_seeds_and_describes_plans(tmp_path):
    from experiments.rq2_behavior import run_behavior
    from navplan.rl.imitation import make_planner

    tiny = TINY_HEAD
    pairs = []
    for seed in range(2):
        for name in ("fast", "slow"):
            import torch

            torch.manual_seed(seed)
            make_planner(name, "cpu", tiny, False).save(tmp_path / f"{name}{seed}")
        pairs.append((str(tmp_path / f"fast{seed}"), str(tmp_path / f"slow{seed}")))
    result = run_behavior(pairs, "synthetic-mini", str(tmp_path / "behavior.json"), limit=12)
    assert result["seeds"] == 2 and result["scenes"] == 12
    for wins in result["decisive_wins"].values():
        assert wins["simple"]["slow"] + wins["complex"]["slow"] == wins["slow"]
        assert wins["slow"] + wins["fast"] <= 12
    # a larger margin never counts more
    assert result["decisive_wins"]["0.2"]["slow"] >= result["decisive_wins"]["0.9"]["slow"]
    stats = result["behavior"]["fast"]["all"]
    assert stats["path_length"] >= 0 and stats["hard_brake_segments"] >= 0 and "min_obstacle_distance" in stats
