"""The paper's RQ2 over seeds: per-scene advantage of the slow branch over the fast one, decisive
wins at tau = 0.2 / 0.5 / 0.9 counted only where one branch wins in every seed, the breakdown by
scene family (simple = `simple_lane_keep`, complex = the rest merged), and the behavior
statistics of both branches' plans on the full split and on the significant subset (scenes with a
decisive win at the smallest tau). The minimum obstacle distance is the smallest box clearance
to a constant-velocity agent over the plan (`selection.interaction`)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from navplan.core.atomic import write_json
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.behavior import TAUS, advantage, behavior_statistics, win_table
from navplan.evaluation.cli.commands import Command, add_scenes_argument, pairs, print_json, run_command
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.scoring.scorer import score_many
from navplan.selection.interaction import interaction_features_numpy

SIMPLE = {"simple_lane_keep"}


def _plans_and_scores(folder: str, obs: dict, entries) -> tuple[np.ndarray, np.ndarray]:
    planner = DiffusionPlanner.load(folder)
    plans = planner.plan_in_batches(obs)
    return plans, np.array(
        [r.PDMS[0] for r in score_many([(e.cache, p[None]) for e, p in zip(entries, plans, strict=False)], "v1")]
    )


def _obstacle_distance(obs: dict, plans: np.ndarray) -> np.ndarray:
    features = interaction_features_numpy(obs, plans[:, None])[:, 0]
    per_pose = features[:, :64].reshape(-1, 8, 8)
    return 10.0 * np.minimum(per_pose[..., 0], per_pose[..., 1]).min(axis=1)  # metres, clipped at 20


def run_behavior(
    pairs: Sequence[tuple[str, str]],
    split: str = "synthetic-test",
    out: str = "results/behavior.json",
    limit: int | None = None,
) -> dict:
    cache = scene_cache(split, OBSERVATION, limit)
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    families = [(e.cache.scene.tags[0],) for e in entries]
    scores, plans = {"fast": [], "slow": []}, {"fast": [], "slow": []}
    for fast_dir, slow_dir in pairs:
        for name, folder in (("fast", fast_dir), ("slow", slow_dir)):
            p, s = _plans_and_scores(folder, obs, entries)
            plans[name].append(p)
            scores[name].append(s)
    slow, fast = np.stack(scores["slow"]), np.stack(scores["fast"])  # [seeds, N]
    adv = advantage(slow, fast)
    wins = win_table(slow, fast, families, SIMPLE)
    tau = min(TAUS)
    significant = np.all(slow - fast > tau, axis=0) | np.all(fast - slow > tau, axis=0)
    stats = {}
    for name in ("fast", "slow"):
        p = plans[name][0]
        distance = _obstacle_distance(obs, p)
        stats[name] = {
            "all": behavior_statistics(p, distance),
            "significant": behavior_statistics(p[significant], distance[significant]) if significant.any() else None,
        }
    result = {
        "split": split,
        "scenes": len(entries),
        "seeds": len(pairs),
        "pdms": {"fast": float(fast.mean()), "slow": float(slow.mean())},
        "advantage_slow_minus_fast": {
            "mean": float(adv.mean()),
            "slow_better_share": float(np.mean(adv > 0)),
            "fast_better_share": float(np.mean(adv < 0)),
        },
        "decisive_wins": {
            str(t): {"slow" if k == "a" else "fast": v for k, v in w["all"].items()}
            | {
                "simple": {"slow": w["simple"]["a"], "fast": w["simple"]["b"]},
                "complex": {"slow": w["complex"]["a"], "fast": w["complex"]["b"]},
            }
            for t, w in wins.items()
        },
        "significant_scenes": int(significant.sum()),
        "behavior": stats,
    }
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument(
        "planners", nargs="+", help="FAST SLOW [FAST SLOW ...]: one pair of saved branch folders per seed"
    )
    add_scenes_argument(parser)
    parser.add_argument("--out", default="results/behavior.json")


def _run(args) -> int:
    result = run_behavior(pairs(args.planners, "behavior"), args.scenes, args.out)
    print_json({k: result[k] for k in ("scenes", "seeds", "pdms", "decisive_wins")})
    return 0


COMMAND = Command("RQ2 over seeds: per-scene advantage, decisive wins by family, behavior statistics", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.rq2_behavior")


if __name__ == "__main__":
    sys.exit(main())
