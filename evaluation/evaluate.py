"""`navplan evaluate`: a rule-based policy over any scene source, mean sub-scores as a table or JSON.

Every scene is scored under v1 (PDMS) and v2 (per-frame EPDMS without EC, which needs two frames);
the figures are fractions in [0, 1].
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from envs.data.sources import open_source
from envs.scene import Scene
from envs.scoring.cache import ScoringCache
from envs.scoring.scorer import score
from evaluation.render import baseline_plan

SOURCES = ("av2", "navsim", "synthetic", "highway", "json", "store")
V1_COLUMNS = ("NC", "DAC", "DDC", "EP", "TTC", "C", "PDMS")
V2_COLUMNS = ("TLC", "LK", "HC", "EPDMS")


def load_scenes(source: str, path: str | None) -> list[Scene]:
    if source == "av2":
        from envs.data.av2 import load_av2_logs

        return load_av2_logs(_required(path, source))
    if source == "navsim":
        from envs.data.navsim import load_navsim_scenes

        return load_navsim_scenes(_required(path, source))
    if source in ("synthetic", "highway"):
        spec = path or ("synthetic-test" if source == "synthetic" else "highway-1000")
    else:
        spec = _required(path, source)
    scenes = open_source(spec)
    return [scenes.scene(i) for i in range(len(scenes))]


def _required(path: str | None, source: str) -> str:
    if path is None:
        raise ValueError(f"--source {source} needs --path")
    if not Path(path).exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    return path


def evaluate_rule_based(policy: str, scenes: list[Scene]) -> list[dict]:
    """One row per scene: the v1 and v2 sub-scores of the policy's plan."""
    rows = []
    for scene in tqdm(scenes, desc=f"evaluating {policy}", disable=len(scenes) < 20):
        cache = ScoringCache(scene)
        plan = baseline_plan(policy, cache, "v1")
        v1 = score(cache, plan[None], "v1").row(0)
        v2 = score(cache, plan[None], "v2").row(0)
        rows.append({"token": scene.token, **{k: v1[k] for k in V1_COLUMNS}, **{k: v2[k] for k in V2_COLUMNS}})
    return rows


def summary(rows: list[dict]) -> dict:
    return {name: float(np.mean([row[name] for row in rows])) for name in V1_COLUMNS + V2_COLUMNS}


def run_evaluate(source: str, path: str | None, policy: str, as_json: bool) -> int:
    try:
        scenes = load_scenes(source, path)
    except (ValueError, FileNotFoundError, KeyError) as error:
        print(f"navplan evaluate: {error}", file=sys.stderr)
        return 2
    rows = evaluate_rule_based(policy, scenes)
    means = summary(rows)
    if as_json:
        print(json.dumps({"source": source, "policy": policy, "scenes": len(rows), **means}))
        return 0
    names = V1_COLUMNS + V2_COLUMNS
    print(f"{policy} on {len(rows)} {source} scenes (%)")
    print("| " + " | ".join(names) + " |")
    print("|" + "---|" * len(names))
    print("| " + " | ".join(f"{100 * means[n]:.1f}" for n in names) + " |")
    return 0
