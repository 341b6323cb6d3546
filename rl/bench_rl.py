"""`make bench-rl`: for both demo branches and 3 seeds, IL to its validation plateau, then RL at
the default reward weights; both planners scored on synthetic-test (v1 PDMS and sub-scores, v2 LK
and HC). One JSON line per run, then a summary line per branch with the mean, the seed spread and
whether RL's gain clears 1 point and twice the spread with LK and HC within 1 point."""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from policies.branches import OBSERVATION
from policies.planner import DiffusionPlanner
from rl.data import evaluate_planner, scene_cache
from rl.imitation import ILConfig, train_il
from rl.refine import RLConfig, refine

IL_STEPS = int(os.environ.get("NAVPLAN_BENCH_IL_STEPS", 1500))
RL_STEPS = int(os.environ.get("NAVPLAN_BENCH_RL_STEPS", 30))
SEEDS = tuple(int(s) for s in os.environ.get("NAVPLAN_BENCH_SEEDS", "0,1,2").split(","))
OUT = os.environ.get("NAVPLAN_BENCH_OUT", "results/bench_rl")


def test_scores(planner: DiffusionPlanner, test) -> dict:
    v1 = evaluate_planner(planner, test, "v1")
    v2 = evaluate_planner(planner, test, "v2")
    return {"pdms": v1["PDMS"], "c": v1["C"], "ep": v1["EP"], "nc": v1["NC"], "dac": v1["DAC"], "lk": v2["LK"], "hc": v2["HC"], "epdms": v2["EPDMS"]}


def run(branch: str, seed: int, test) -> dict:
    folder = f"{OUT}/{branch}/seed{seed}"
    started = time.time()
    train_il(ILConfig(branch=branch, seed=seed, steps=IL_STEPS, freeze_backbone=branch == "slow", val_limit=120, eval_every=250,
                      out=f"{folder}/il", progress=False))
    il_scores = test_scores(DiffusionPlanner.load(f"{folder}/il/best"), test)
    # larger groups, a small step and a low sampling floor: the only settings that did not lose PDMS at a
    # CPU budget (ReCogDrive's own: B 8 x G 8, lr 1e-4, floor 0.04; see the RL notes)
    rl = refine(RLConfig(init=f"{folder}/il/best", seed=seed, steps=RL_STEPS, val_limit=120, eval_every=10, out=f"{folder}/rl", progress=False,
                         scenes_per_step=16, group_size=16, lr=1e-5, sample_std_floor=0.01))
    rl_scores = test_scores(DiffusionPlanner.load(f"{folder}/rl/best") if os.path.exists(f"{folder}/rl/best") else DiffusionPlanner.load(f"{folder}/il/best"), test)
    row = {"bench": "rl", "branch": branch, "seed": seed}
    for key in il_scores:
        row[f"{key}_il"], row[f"{key}_rl"] = round(100 * il_scores[key], 2), round(100 * rl_scores[key], 2)
    row.update({"wall_s": round(time.time() - started, 1), "plans_per_s": round(rl["plans_per_s"], 1), "score_share": round(rl["score_share"], 3)})
    return row


def main() -> int:
    test = scene_cache("synthetic-test", OBSERVATION)
    for branch in ("fast", "slow"):
        rows = []
        for seed in SEEDS:
            rows.append(run(branch, seed, test))
            print(json.dumps(rows[-1]), flush=True)
        gain = np.array([r["pdms_rl"] - r["pdms_il"] for r in rows])
        spread = float(np.std([r["pdms_rl"] for r in rows]) + np.std([r["pdms_il"] for r in rows]))
        lk = float(np.mean([r["lk_il"] - r["lk_rl"] for r in rows]))
        hc = float(np.mean([r["hc_il"] - r["hc_rl"] for r in rows]))
        print(json.dumps({"bench": "rl_summary", "branch": branch, "seeds": len(rows), "pdms_il": float(np.mean([r["pdms_il"] for r in rows])),
                          "pdms_rl": float(np.mean([r["pdms_rl"] for r in rows])), "gain": float(gain.mean()), "spread": spread,
                          "lk_drop": lk, "hc_drop": hc, "ec": "not measured (needs planning on the previous frame, issue 9)",
                          "holds": bool(gain.mean() >= 1.0 and gain.mean() > 2 * spread and lk <= 1.0 and hc <= 1.0)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
