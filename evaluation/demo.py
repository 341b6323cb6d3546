"""`make demo` at this stage: the rule-based baselines on the synthetic test split, per tag.

Prints NAVSIM's v1 columns (NC, DAC, DDC, TTC, C, EP, PDMS) for the logged human, constant
velocity and PDM-Closed, per scenario tag and overall, and writes them to results/.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from navplan.envs.atomic import atomic_path, write_json
from navplan.envs.data.synthetic import TAGS, generate_scene, split_size
from navplan.envs.planning.baselines import constant_velocity_plan, human_plan, pdm_closed_plan
from navplan.envs.scoring.cache import ScoringCache
from navplan.envs.scoring.scorer import score

COLUMNS = ("NC", "DAC", "DDC", "TTC", "C", "EP", "PDMS")
POLICIES = ("human", "constant_velocity", "pdm_closed")


def evaluate_baselines(split: str, limit: int | None = None) -> list[dict]:
    """One row per (scene, policy) with the v1 sub-scores."""
    rows = []
    n = split_size(split) if limit is None else min(limit, split_size(split))
    for i in tqdm(range(n), desc=f"scoring {split}", unit="scene"):
        scene = generate_scene(split, i)
        cache = ScoringCache(scene)
        plans = np.stack([human_plan(scene), constant_velocity_plan(scene), pdm_closed_plan(cache)])
        result = score(cache, plans, "v1")
        for j, policy in enumerate(POLICIES):
            row = {"scene": scene.token, "tag": scene.tags[0], "policy": policy}
            row.update({c: float(getattr(result, c)[j]) for c in COLUMNS})
            rows.append(row)
    return rows


def summarise(rows: list[dict]) -> dict:
    """{policy: {group: {column: mean}}} for every tag and "all"."""
    out: dict = {}
    for policy in POLICIES:
        mine = [r for r in rows if r["policy"] == policy]
        groups = {"all": mine} | {tag: [r for r in mine if r["tag"] == tag] for tag in TAGS}
        out[policy] = {
            g: {c: float(np.mean([r[c] for r in rs])) for c in COLUMNS} | {"scenes": len(rs)} for g, rs in groups.items() if rs
        }
    return out


def markdown_table(summary: dict) -> str:
    lines = ["| group | policy | scenes | " + " | ".join(COLUMNS) + " |", "|---|---|---|" + "---|" * len(COLUMNS)]
    groups = ["all"] + [t for t in TAGS if t in summary[POLICIES[0]]]
    for g in groups:
        for policy in POLICIES:
            s = summary[policy][g]
            lines.append(f"| {g} | {policy} | {s['scenes']} | " + " | ".join(f"{100 * s[c]:.1f}" for c in COLUMNS) + " |")
    return "\n".join(lines)


def run_demo(split: str, limit: int | None, out: str) -> int:
    start = time.time()
    rows = evaluate_baselines(split, limit)
    summary = summarise(rows)
    table = markdown_table(summary)
    cv = [r for r in rows if r["policy"] == "constant_velocity"]
    cv_fail = float(np.mean([(r["NC"] < 1) or (r["DAC"] < 1) for r in cv]))
    with atomic_path(Path(out) / "baselines.md") as tmp:
        tmp.write_text(table + "\n")
    write_json(Path(out) / "baselines.json", {"split": split, "summary": summary, "cv_fails_nc_or_dac": cv_fail, "wall_s": time.time() - start})
    print(f"\nPDMS sub-scores (%, NAVSIM v1.1) on {split}, {len(cv)} scenes\n")
    print(table)
    print(f"\nconstant velocity fails NC or DAC on {100 * cv_fail:.1f} % of scenes; wall {time.time() - start:.1f} s")
    return 0


def write_split(split: str, out: str, limit: int | None) -> int:
    from navplan.envs.data.json_scene import JsonScene, write_json_scene

    n = split_size(split) if limit is None else min(limit, split_size(split))
    for i in tqdm(range(n), desc=f"writing {split}", unit="scene"):
        scene = generate_scene(split, i)
        write_json_scene(JsonScene(scene, ()), Path(out) / f"{scene.token}.json")
    return 0
