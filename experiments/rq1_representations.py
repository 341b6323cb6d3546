"""The paper's RQ1 over seeds: do the fast and slow branches encode the same scene? For each FAST SLOW
pair (one pair per seed) the library's analysis (`navplan.evaluation.analyze`: linear CKA, PCA-whitened
CCA at the backbone and decision levels, the Shared--Unique SAE with its shuffled-pair control), then
the mean and sample spread over seeds of the headline numbers, written to one JSON file.

    python -m experiments.rq1_representations F0 S0 F1 S1 F2 S2 --scenes synthetic-val
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from navplan.core.atomic import write_json
from navplan.evaluation.analyze import run_analysis
from navplan.evaluation.cli.commands import Command, add_scenes_argument, pairs, positive_int, print_json, run_command
from navplan.evaluation.paired import seed_spread
from navplan.evaluation.sae import SAEConfig

HEADLINES = {
    **{
        f"{level}_{name}": (level, name)
        for level in ("backbone", "decision")
        for name in ("cka", "cca_mean@10", "cca_aligned_energy_fast", "cca_aligned_energy_slow")
    },
    **{
        f"{level}_{name}_{field}": (level, "null", name, field)
        for level in ("backbone", "decision")
        for name in ("cka", "cca_mean@10")
        for field in ("null_mean", "p_value")
    },
    "sae_cka_shared": ("sae_decision", "cka_shared"),
    "sae_shuffled_cka_shared": ("sae_decision", "shuffled_cka_shared"),
}
"""name -> path of keys into `run_analysis`'s result: each statistic, its permutation null's mean
and p-value, the SAE's held-out figures."""


def _at(result: dict, path: tuple[str, ...]) -> float:
    for key in path:
        result = result[key]
    return float(result)


def run_representations(
    pairs_: Sequence[tuple[str, str]],
    scenes: str = "synthetic-val",
    out: str = "results/rq1.json",
    limit: int | None = None,
    sae: SAEConfig = SAEConfig(),
    threads: int = 2,
) -> dict:
    """One analysis per pair under `<out stem>/seed<i>/`, and their mean and spread per headline number."""
    folder = Path(out).with_suffix("")
    per_seed = [
        run_analysis(fast, slow, scenes, str(folder / f"seed{i}"), limit, sae=sae, threads=threads)
        for i, (fast, slow) in enumerate(pairs_)
    ]
    rows = {}
    for name, path in HEADLINES.items():
        values = [_at(result, path) for result in per_seed]
        spread = seed_spread(values)
        rows[name] = {"mean": float(np.mean(values)), "spread": spread, "per_seed": values}
    result = {"scenes": scenes, "seeds": len(per_seed), "pairs": [list(p) for p in pairs_], "rows": rows}
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument(
        "planners", nargs="+", help="FAST SLOW [FAST SLOW ...]: one pair of saved branch folders per seed"
    )
    add_scenes_argument(parser, default="synthetic-val")
    parser.add_argument("--limit", type=positive_int, default=None)
    parser.add_argument("--out", default="results/rq1.json")


def _run(args) -> int:
    print_json(
        run_representations(pairs(args.planners, "rq1_representations"), args.scenes, args.out, args.limit)["rows"]
    )
    return 0


COMMAND = Command(
    "RQ1 over seeds: CKA, CCA and the Shared-Unique SAE between the branches, mean and spread", _arguments, _run
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.rq1_representations")


if __name__ == "__main__":
    sys.exit(main())
