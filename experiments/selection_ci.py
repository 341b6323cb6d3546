"""Selection wrappers against single planners with confidence intervals: paired bootstrap over the
scenes of benchmark results (`navplan benchmark` parquet files, one per policy, same scenes).

For each selection method: its mean score, its paired difference to the reference single planner
(the one chosen on val, named by the caller) and to every other single planner, each with a 95 %
percentile interval over 10,000 resamples of the scenes, and the share of the oracle's gap it closes
(the oracle picks, per scene, the best of the named planners' plans), from the reference and, the
stricter control, from the single planner best on these scenes; and each policy's latency per scene
from the benchmark's latency sidecars, where they are there.

    python -m experiments.selection_ci results/demo --reference slow --methods hybriddrive dualdrive \\
        --singles fast slow pdm_closed constant_velocity --oracle-of fast slow --out results/selection_ci.json
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from navplan.core.atomic import write_json
from navplan.evaluation.benchmark import latency_path
from navplan.evaluation.cli.commands import Command, positive_int, print_json, run_command
from navplan.evaluation.paired import RESAMPLES, gap_closed_if_any, paired_bootstrap


def load_scores(folder: Path, names: Sequence[str], score: str) -> tuple[list[str], dict[str, np.ndarray]]:
    """(tokens, {name: scores}) on the scenes every policy scored validly, in one order."""
    tables = {}
    for name in names:
        path = folder / f"{name}.parquet"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no benchmark result for policy {name!r}")
        table = pq.read_table(path).to_pydict()
        if score not in table:
            raise KeyError(f"{path}: no column {score!r}; columns: {sorted(table)}")
        tables[name] = {t: s for t, s, ok in zip(table["token"], table[score], table["valid"], strict=True) if ok}
    tokens = sorted(set.intersection(*(set(t) for t in tables.values())))
    if len(tokens) < 2:
        raise ValueError(f"{folder}: fewer than 2 scenes scored validly by all of {list(names)}")
    return tokens, {name: np.array([tables[name][t] for t in tokens], dtype=np.float64) for name in names}


def load_latency(folder: Path, names: Sequence[str]) -> dict[str, dict]:
    """Per policy, from its benchmark's latency sidecar where it has one: the median and mean
    milliseconds per scene of its whole plan call (a batch's wall time over its scenes; a selection
    wrapper's scorer and the map features it reads included) and the batch size."""
    out = {}
    for name in names:
        path = latency_path(folder / f"{name}.parquet")
        if path.is_file():
            table = pq.read_table(path).to_pydict()
            ms = np.array(table["latency_ms"], dtype=np.float64)
            ms = ms[np.isfinite(ms)]
            out[name] = {
                "median_ms": float(np.median(ms)),
                "mean_ms": float(np.mean(ms)),
                "batch_size": float(np.median(table["batch_size"])),
            }
    return out


def run_selection_ci(
    folder: str,
    reference: str,
    methods: Sequence[str],
    singles: Sequence[str],
    oracle_of: Sequence[str],
    score: str = "PDMS_v1",
    resamples: int = RESAMPLES,
    seed: int = 0,
    out: str = "results/selection_ci.json",
) -> dict:
    if reference not in singles:
        raise ValueError(f"--reference {reference!r} must be one of --singles {list(singles)}")
    names = list(dict.fromkeys([*methods, *singles, *oracle_of]))
    tokens, scores = load_scores(Path(folder), names, score)
    oracle = np.max(np.stack([scores[n] for n in oracle_of]), axis=0)
    best_on_test = max(singles, key=lambda n: scores[n].mean())
    result = {
        "folder": str(folder),
        "score": score,
        "scenes": len(tokens),
        "reference": reference,
        "best_single_on_these_scenes": best_on_test,
        "means": {name: float(scores[name].mean()) for name in names} | {"oracle": float(oracle.mean())},
        "oracle_of": list(oracle_of),
        "latency": load_latency(Path(folder), names),
        "methods": {},
    }
    for method in methods:
        result["methods"][method] = {
            "against": {
                single: paired_bootstrap(scores[method], scores[single], resamples, seed).as_dict()
                for single in singles
            },
            "oracle_gap_closed": gap_closed_if_any(scores[method], scores[reference], oracle, resamples, seed),
            # the stricter control: the single planner that is best on these very scenes
            "oracle_gap_closed_from_best_single": gap_closed_if_any(
                scores[method], scores[best_on_test], oracle, resamples, seed
            ),
        }
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument("folder", help="benchmark results: <folder>/<policy>.parquet")
    parser.add_argument("--reference", required=True, help="the single planner chosen on val")
    parser.add_argument("--methods", nargs="+", required=True, help="selection wrappers to compare")
    parser.add_argument("--singles", nargs="+", required=True, help="single planners (controls included)")
    parser.add_argument("--oracle-of", nargs="+", required=True, help="planners the per-scene oracle picks among")
    parser.add_argument("--score", default="PDMS_v1")
    parser.add_argument("--resamples", type=positive_int, default=RESAMPLES)
    parser.add_argument("--out", default="results/selection_ci.json")


def _run(args) -> int:
    result = run_selection_ci(
        args.folder, args.reference, args.methods, args.singles, args.oracle_of, args.score, args.resamples, 0, args.out
    )
    print_json({k: result[k] for k in ("scenes", "reference", "means")})
    return 0


COMMAND = Command(
    "selection wrappers against single planners: paired bootstrap intervals over scenes", _arguments, _run
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.selection_ci")


if __name__ == "__main__":
    sys.exit(main())
