"""`navplan evaluate`: mean v1 / v2 sub-scores of a policy over a scene source given as `--source
KIND --path PATH`, as a table or one JSON object (fractions in [0, 1]; undefined ones null). It is
the benchmark runner (`evaluation.benchmark`) with its per-scene rows summarised in a temporary
folder; EPDMS includes EC where the source holds the previous frames. `--source` must name what
`--path` holds: a mismatch is a usage error, not a silent reading of something else."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from navplan.envs.atomic import strict_json
from navplan.envs.data.sources import source_kind
from navplan.envs.object_spec import SpecError
from navplan.evaluation.benchmark import NAVSIM_V1_TABLE, NAVSIM_V2_TABLE, evaluate, failures, summary
from navplan.evaluation.policy_spec import policy_label

V2_ONLY = tuple(name for name in NAVSIM_V2_TABLE if name not in NAVSIM_V1_TABLE)
DEFAULT_PATHS = {"synthetic": "synthetic-test", "highway": "highway-1000"}


def scene_spec(source: str, path: str | None) -> str:
    """The scene spec `open_source` reads for a --source / --path pair, checked to be of that kind."""
    spec = path if path is not None else DEFAULT_PATHS.get(source)
    if spec is None:
        raise SpecError(f"--source {source} needs --path")
    kind = source_kind(spec)
    if kind != source:
        raise SpecError(f"--source {source}, but --path {spec!r} holds {kind} scenes")
    return spec


def run_evaluate(source: str, path: str | None, policy: str, as_json: bool, policy_kwargs: dict | None = None, limit: int | None = None) -> int:
    spec = scene_spec(source, path)
    with tempfile.TemporaryDirectory() as folder:
        table = evaluate(policy, spec, Path(folder) / "rows.parquet", progress=not as_json, policy_kwargs=policy_kwargs, limit=limit)
    result = summary(table)
    means = {name: result["all"][f"{name}_v1"] for name in NAVSIM_V1_TABLE}
    means.update({name: result["all"][f"{name}_v2"] for name in V2_ONLY})
    if as_json:
        print(json.dumps(strict_json({"source": source, "policy": policy_label(policy), "scenes": result["all"]["scenes"],
                                      "invalid": result["invalid"], **means}), allow_nan=False))
    else:
        names = list(means)
        print(f"{policy_label(policy)} on {result['all']['scenes']} {source} scenes (%)")
        print("| " + " | ".join(names) + " |")
        print("|" + "---|" * len(names))
        print("| " + " | ".join("-" if means[n] != means[n] else f"{100 * means[n]:.1f}" for n in names) + " |")
    for line in failures(table):
        print(f"invalid: {line}", file=sys.stderr)
    return 1 if result["invalid"] else 0
