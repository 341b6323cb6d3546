"""`navplan evaluate`: mean v1 / v2 sub-scores of a policy over a scene source, as a table or one
JSON object (fractions in [0, 1]). It is the benchmark runner (`evaluation.benchmark`) with its
per-scene rows summarised; EPDMS includes EC where the source holds the previous frames."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from navplan.evaluation.benchmark import NAVSIM_V1_TABLE, NAVSIM_V2_TABLE, evaluate, summary

V2_ONLY = tuple(name for name in NAVSIM_V2_TABLE if name not in NAVSIM_V1_TABLE)


def scene_spec(source: str, path: str | None) -> str:
    """The scene-source string `open_source` reads, for a --source / --path pair."""
    if source in ("synthetic", "highway"):
        return path or ("synthetic-test" if source == "synthetic" else "highway-1000")
    if path is None:
        raise ValueError(f"--source {source} needs --path")
    if not Path(path).exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    return path


def run_evaluate(source: str, path: str | None, policy: str, as_json: bool) -> int:
    try:
        spec = scene_spec(source, path)
    except (ValueError, FileNotFoundError) as error:
        print(f"navplan evaluate: {error}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as folder:
        result = summary(evaluate(policy, spec, Path(folder) / "rows.parquet", progress=not as_json))
    means = {name: result["all"][f"{name}_v1"] for name in NAVSIM_V1_TABLE}
    means.update({name: result["all"][f"{name}_v2"] for name in V2_ONLY})
    if as_json:
        print(json.dumps({"source": source, "policy": policy, "scenes": result["all"]["scenes"], "invalid": result["invalid"], **means}))
        return 0
    names = list(means)
    print(f"{policy} on {result['all']['scenes']} {source} scenes (%)")
    print("| " + " | ".join(names) + " |")
    print("|" + "---|" * len(names))
    print("| " + " | ".join(f"{100 * means[n]:.1f}" for n in names) + " |")
    return 0
