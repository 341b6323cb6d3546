"""The tables of the selection studies (`experiments/rq3_selection.py`, `experiments/rq3_gating.py`):
the single planner a user would deploy (chosen on val), every selector's mean and spread over seeds
with the checks the paper's claims need, why interpolated candidates help or not, and the gating table."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from navplan.core.atomic import write_json
from navplan.evaluation.paired import seed_spread

MAX_SLOW_SHARE = 0.3
DECISIVE_GAP = 0.2  # PDMS: a candidate pair this far apart decides a scene


def val_chosen(singles: dict[str, dict]) -> str:
    """The single planner the wrappers are measured against: the one a user would deploy, best mean
    PDMS on val (`singles[name]["val"]`, per scene), never on test; the first listed wins a tie."""
    return max(singles, key=lambda name: singles[name]["val"].mean())


def candidate_diagnostics(truth: np.ndarray, meta: np.ndarray, alphas: np.ndarray, tie: float = 1e-9) -> dict:
    """Why interpolated candidates help or not, from each scene's true PDMS and the scorer's
    meta-score of every candidate ([N, C], endpoints first and last):

    - headroom: how often, and by how much, an interior candidate truly beats both endpoints (the
      most the interpolations can add over a perfect choice between the two plans);
    - calibration per candidate: mean predicted against mean true PDMS and the mean absolute error;
    - ranking AUC within scenes: of the candidate pairs whose true PDMS differ, the share the scorer
      orders rightly (ties in the score count half), over all pairs, the endpoint pair only, and the
      pairs of an interior candidate with an endpoint, and the decisive pairs (true PDMS more than
      `DECISIVE_GAP` apart, where picking wrong costs);
    - what the scorer did: how often it picked an interior candidate, and the true PDMS of those picks
      against its own endpoint pick on the same scenes."""
    truth, meta = np.asarray(truth, dtype=np.float64), np.asarray(meta, dtype=np.float64)
    if truth.shape != meta.shape or truth.ndim != 2 or truth.shape[1] != len(alphas) or truth.shape[1] < 3:
        raise ValueError(f"truth {truth.shape} and meta {meta.shape} must both be [scenes, {len(alphas)}]")
    n, c = truth.shape
    interior, ends = truth[:, 1:-1].max(1), np.maximum(truth[:, 0], truth[:, -1])
    beats = interior > ends + tie

    i, j = np.triu_indices(c, k=1)
    true_diff, meta_diff = truth[:, i] - truth[:, j], meta[:, i] - meta[:, j]
    counted = np.abs(true_diff) > tie
    agree = np.where(np.abs(meta_diff) > 0, (np.sign(meta_diff) == np.sign(true_diff)).astype(float), 0.5)

    def auc(pairs: np.ndarray, among: np.ndarray = counted) -> dict:
        mask = among & pairs[None]
        return {"auc": float(agree[mask].mean()) if mask.any() else None, "pairs": int(mask.sum())}

    endpoint_pair = (i == 0) & (j == c - 1)
    interior_endpoint = ((i == 0) | (j == c - 1)) & ~endpoint_pair
    picked = meta.argmax(1)
    endpoint_pick = np.where(meta[:, 0] >= meta[:, -1], 0, c - 1)
    rows = np.arange(n)
    took_interior = (picked > 0) & (picked < c - 1)
    return {
        "scenes": n,
        "headroom": {
            "interior_beats_both_endpoints_share": float(beats.mean()),
            "mean_gain_where_it_does": float((interior - ends)[beats].mean()) if beats.any() else 0.0,
            "oracle_of_all_minus_oracle_of_endpoints": float(truth.max(1).mean() - ends.mean()),
        },
        "per_candidate": [
            {
                "alpha": float(a),
                "true_pdms": float(truth[:, k].mean()),
                "predicted": float(meta[:, k].mean()),
                "mae": float(np.abs(meta[:, k] - truth[:, k]).mean()),
                "picked_share": float((picked == k).mean()),
                "truly_best_share": float((truth[:, k] >= truth.max(1) - tie).mean()),
            }
            for k, a in enumerate(alphas)
        ],
        "ranking_auc": {
            "all_pairs": auc(np.ones_like(i, dtype=bool)),
            "endpoint_pair": auc(endpoint_pair),
            "interior_with_endpoint": auc(interior_endpoint),
            # the pairs a choice matters for: true PDMS more than DECISIVE_GAP apart
            "decisive_pairs": auc(np.ones_like(i, dtype=bool), np.abs(true_diff) > DECISIVE_GAP),
        },
        "scorer_picks": {
            "interior_share": float(took_interior.mean()),
            "pdms_of_interior_picks": float(truth[rows, picked][took_interior].mean()) if took_interior.any() else None,
            "pdms_of_its_endpoint_pick_there": float(truth[rows, endpoint_pick][took_interior].mean())
            if took_interior.any()
            else None,
        },
    }


def aggregate_selection(results: Sequence[dict]) -> dict:
    """Mean and spread (sample std over seeds) of every row, the sweep and the tail counts."""
    methods = [r["method"] for r in results[0]["rows"]]
    rows = []
    for method in methods:
        values = np.array([next(x["PDMS"] for x in r["rows"] if x["method"] == method) for r in results])
        row = {
            "method": method,
            "PDMS": float(values.mean()),
            "spread": seed_spread(values),
            "per_seed": values.tolist(),
        }
        if method == "dualdrive":
            for key in ("slow_share", "mean_ms", "gamma"):
                row[key] = float(np.mean([next(x[key] for x in r["rows"] if x["method"] == method) for r in results]))
        rows.append(row)
    by = {r["method"]: r for r in rows}
    per_seed_better = np.maximum(by["fast"]["per_seed"], by["slow"]["per_seed"])
    gain = np.array(by["hybriddrive"]["per_seed"]) - per_seed_better
    gap = np.array(by["oracle_best_of_11"]["per_seed"]) - per_seed_better
    sweep = [
        {k: float(np.mean([r["dualdrive_sweep"][i][k] for r in results])) for k in ("fast_share", "PDMS", "mean_ms")}
        for i in range(len(results[0]["dualdrive_sweep"]))
    ]
    better_branch = "fast" if by["fast"]["PDMS"] >= by["slow"]["PDMS"] else "slow"
    val_best = [r["paired"]["val_best_single"] for r in results]
    val_best_pdms = np.array([by[name]["per_seed"][i] for i, name in enumerate(val_best)])
    hybrid_ms = float(np.mean([r["latency_ms"]["hybrid"] for r in results]))
    checks = {
        "hybrid_gain_over_better_branch": float(gain.mean()),
        "hybrid_gain_spread": seed_spread(gain),
        "hybrid_beats_better_branch_by_2_spreads": bool(
            by["hybriddrive"]["PDMS"] - by[better_branch]["PDMS"]
            > 2 * max(by["hybriddrive"]["spread"], by[better_branch]["spread"])
        ),
        "hybrid_gain_exceeds_2_paired_spreads": bool(len(gain) > 1 and gain.mean() > 2 * seed_spread(gain)),
        "hybrid_recovers_oracle_gap": float(np.mean(gain / np.where(gap > 0, gap, np.nan))),
        "within_best_of_6_below_cross_best_of_2": bool(
            max(by["fast_best_of_6"]["PDMS"], by["slow_best_of_6"]["PDMS"]) < by["oracle_best_of_2"]["PDMS"]
        ),
        "dual_within_0.3_of_better_branch": bool(by["dualdrive"]["PDMS"] >= by[better_branch]["PDMS"] - 0.003),
        "dual_slow_share_at_most_0.3": bool(by["dualdrive"]["slow_share"] <= MAX_SLOW_SHARE),
        "dual_latency_vs_hybrid": hybrid_ms / by["dualdrive"]["mean_ms"],
    }
    for method in ("hybriddrive", "dualdrive"):
        gains = np.array(by[method]["per_seed"]) - val_best_pdms
        checks[f"{method}_gain_over_val_best_single"] = float(gains.mean())
        checks[f"{method}_gain_over_val_best_single_spread"] = seed_spread(gains)
        # the share of the gap from the val-chosen single planner to the oracle of the two branches it
        # closes, over the seeds with a gap (`hybrid_recovers_oracle_gap` is the older reading: from the
        # better branch on test to the Best-of-11 oracle)
        shares = gap_shares(results, method)
        checks[f"{method}_oracle_gap_closed"] = float(shares.mean()) if len(shares) else None
        checks[f"{method}_oracle_gap_closed_spread"] = seed_spread(shares)
    # an AUC needs both classes
    return {
        "rows": rows,
        "seeds": [r["seed"] for r in results],
        "val_best_single": val_best,
        "checks": checks,
        "paired": [r["paired"] for r in results],  # each seed's intervals over scenes
        "dualdrive_sweep": sweep,
        "tail_risk": {
            name: {g: float(np.mean([r["tail_risk"][name][g] for r in results])) for g in results[0]["tail_risk"][name]}
            for name in results[0]["tail_risk"]
        },
        "scorer_quality": {
            k: float(np.mean([r["scorer_quality"][k] for r in results if k in r["scorer_quality"]]))
            for k in dict.fromkeys(k for r in results for k in r["scorer_quality"])
        },
        "latency_ms": {k: float(np.mean([r["latency_ms"][k] for r in results])) for k in results[0]["latency_ms"]},
        "candidates": mean_over_seeds([r["candidates"] for r in results]),
        "scenes": results[0]["scenes"],
    }


def gap_shares(results: Sequence[dict], method: str) -> np.ndarray:
    """Each seed's share of the oracle gap the wrapper closes, the seeds without a gap left out."""
    shares = [r["paired"]["methods"][method]["oracle_gap_closed"] for r in results]
    return np.array([share["share"] for share in shares if share is not None])


def mean_over_seeds(values: list):
    """The mean of each number over seeds, nested structure kept (None where any seed has none)."""
    first = values[0]
    if isinstance(first, dict):
        return {k: mean_over_seeds([v[k] for v in values]) for k in first}
    if isinstance(first, list):
        return [mean_over_seeds([v[i] for v in values]) for i in range(len(first))]
    if first is None or any(v is None for v in values):
        return None
    return float(np.mean(values))


def aggregate_gating(paths: list[str | Path], out: str | Path | None = None) -> dict:
    """The table over seeds from finished `run_gating` files: per gate the mean PDMS, its spread
    (sample std) and the per-seed values (and the chosen thresholds), as the README reports it."""
    results = [json.loads(Path(p).read_text()) for p in paths]
    if len({r["scenes"] for r in results}) != 1:
        raise ValueError(f"gating files measured on different test sizes: {[r['scenes'] for r in results]}")
    rows = []
    for i, first in enumerate(results[0]["rows"]):
        values = np.array([r["rows"][i]["PDMS"] for r in results])
        row = {
            "method": first["method"],
            "PDMS": float(values.mean()),
            "spread": seed_spread(values),
            "per_seed": values.tolist(),
        }
        row.update({k: [r["rows"][i][k] for r in results] for k in first if k not in ("method", "PDMS")})
        rows.append(row)
    summary = {"rows": rows, "seeds": [r["seed"] for r in results], "scenes": results[0]["scenes"]}
    if out is not None:
        write_json(out, summary)
    return summary
