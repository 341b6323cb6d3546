"""How far RQ1's statistics are from zero when nothing is shared, and how the permutation null
separates that bias from real alignment.

Two feature sets of `dims` dimensions each, either independent or sharing `shared` latent factors
(the rest independent, plus noise), at each sample size over several seeds: linear CKA, CCA
mean@10, the count of rho > 0.8 and the paper's aligned energy, each beside the mean and 95th
percentile of its permutation null and its p-value. Writes one JSON file (per-seed rows, and
means over the seeds of CKA, CCA mean@10 and aligned energy).

    python -m experiments.rq1_null --out docs/results/rq1_null.json
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np

from navplan.core.atomic import write_json
from navplan.evaluation.cli.commands import Command, positive_int, print_json, run_command
from navplan.evaluation.paired import seed_spread
from navplan.evaluation.representation import permutation_null


def paired_features(n: int, dims: int, shared: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """[n, dims] twice: `shared` common factors and dims - shared private ones per side, each mixed
    by its own random map, plus noise of standard deviation 0.1."""
    rng = np.random.default_rng(seed)
    common = rng.normal(size=(n, shared))

    def side() -> np.ndarray:
        factors = np.concatenate([common, rng.normal(size=(n, dims - shared))], axis=1)
        return factors @ rng.normal(size=(dims, dims)) + 0.1 * rng.normal(size=(n, dims))

    return side(), side()


def null_row(n: int, dims: int, shared: int, seed: int, permutations: int) -> dict:
    x, y = paired_features(n, dims, shared, seed)
    tests = permutation_null(x, y, permutations, seed)
    return {"n": n, "dims": dims, "shared": shared, "seed": seed, **{name: t.as_dict() for name, t in tests.items()}}


def run_null_study(
    sizes: Sequence[int] = (120, 1200),
    shared_counts: Sequence[int] = (0, 5),
    dims: int = 50,
    seeds: int = 5,
    permutations: int = 200,
    out: str = "results/rq1_null.json",
) -> dict:
    rows = [
        null_row(n, dims, shared, seed, permutations)
        for n in sizes
        for shared in shared_counts
        for seed in range(seeds)
    ]
    summary = []
    for n in sizes:
        for shared in shared_counts:
            group = [r for r in rows if r["n"] == n and r["shared"] == shared]
            entry = {"n": n, "shared": shared, "seeds": len(group)}
            for name in ("cka", "cca_mean@10", "aligned_energy_x"):
                entry[name] = {}
                for field in ("value", "null_mean", "null_p95", "p_value"):
                    values = [r[name][field] for r in group]
                    entry[name][field] = float(np.mean(values))
                    entry[name][f"{field}_spread"] = seed_spread(values)
            summary.append(entry)
    result = {"dims": dims, "permutations": permutations, "summary": summary, "rows": rows}
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument("--sizes", type=positive_int, nargs="+", default=[120, 1200])
    parser.add_argument("--dims", type=positive_int, default=50)
    parser.add_argument("--seeds", type=positive_int, default=5)
    parser.add_argument("--permutations", type=positive_int, default=200)
    parser.add_argument("--out", default="results/rq1_null.json")


def _run(args) -> int:
    result = run_null_study(args.sizes, dims=args.dims, seeds=args.seeds, permutations=args.permutations, out=args.out)
    print_json(result["summary"])
    return 0


COMMAND = Command(
    "RQ1's statistics on independent and partly shared features, beside their permutation nulls", _arguments, _run
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.rq1_null")


if __name__ == "__main__":
    sys.exit(main())
