"""The tables and curves of `make bench-rl` (`experiments/bench_rl.py`): each RL arm against its controls
chosen on val, IL against RL per branch, and the validation curves, from the bench's JSON lines or its
run logs, so a finished bench is summarised again without training or scoring anything."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from navplan.core.atomic import atomic_path
from navplan.evaluation.paired import seed_spread

RL_ARMS = ("recogdrive", "evaluated-plan")
CONTROL_ARMS = ("control_speed_scale", "control_more_il")


def summarise_arms(branch: str, rows: list[dict]) -> dict:
    """The best RL arm and the best control chosen on val (mean val PDMS over seeds), and the RL arm's
    gain over the control: the mean per-seed paired test difference (fractions) at eta 0 and eta 1,
    with the sample std of the per-seed gains; `holds` asks gain >= 0.01 and gain > 2 x spread. Every
    arm's rank on val and on test (1 = best) says whether the val choice is the test winner."""
    by_arm: dict[str, dict[int, dict]] = {}
    for row in rows:
        by_arm.setdefault(row["arm"], {})[row["seed"]] = row

    def best(arms):
        present = [a for a in arms if a in by_arm]
        return max(present, key=lambda a: np.mean([r["val_pdms"] for r in by_arm[a].values()])) if present else None

    rl_arm, control = best(RL_ARMS), best(CONTROL_ARMS)
    summary = {"bench": "rl_summary", "branch": branch, "best_rl_arm": rl_arm, "best_control_arm": control}
    if rl_arm is None or control is None:
        return summary
    seeds = sorted(set(by_arm[rl_arm]) & set(by_arm[control]))
    for suffix, key in (("", "pdms"), ("_eta1", "pdms_eta1")):
        gains = [by_arm[rl_arm][s][key] - by_arm[control][s][key] for s in seeds]
        summary[f"gain_over_control{suffix}"] = float(np.mean(gains))
        summary[f"gain_spread{suffix}"] = seed_spread(gains)
        if key == "pdms":
            summary["per_seed_gains"] = gains
    summary["seeds"] = len(seeds)
    summary["holds"] = bool(
        summary["gain_over_control"] >= 0.01 and summary["gain_over_control"] > 2 * summary["gain_spread"]
    )
    summary["arms"] = {
        arm: {
            "val_pdms": float(np.mean([r["val_pdms"] for r in runs.values()])),
            "pdms": float(np.mean([r["pdms"] for r in runs.values()])),
            "pdms_spread": seed_spread([r["pdms"] for r in runs.values()]),
            **{
                key: float(np.mean([r[key] for r in runs.values()]))
                for key in ("pdms_eta1", "epdms")
                if all(key in r for r in runs.values())
            },
        }
        for arm, runs in by_arm.items()
    }
    for split, key in (("val", "val_pdms"), ("test", "pdms")):  # 1 = best: does val choose what wins on test?
        order = sorted(summary["arms"], key=lambda arm: -summary["arms"][arm][key])
        for arm in order:
            summary["arms"][arm][f"{split}_rank"] = order.index(arm) + 1
    return summary


def summarise_file(path: str) -> list[dict]:
    """The `rl_summary` lines of a finished bench's output, from its `rl_arm` lines alone: a summary
    re-read (or redefined) without retraining or rescoring anything."""
    rows = []
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        if line.startswith("{"):
            try:
                row = json.loads(line)
            except ValueError as error:
                raise ValueError(f"{path}:{number}: not a JSON line ({error})") from None
            if row.get("bench") == "rl_arm":
                rows.append(row)
    if not rows:
        raise ValueError(f"{path}: holds no rl_arm lines (the output of make bench-rl)")
    branches = dict.fromkeys(r["branch"] for r in rows)
    return [summarise_arms(branch, [r for r in rows if r["branch"] == branch]) for branch in branches]


def summarise(branch: str, rows: list[dict], av2: str | None = None) -> dict:
    """Mean IL / RL PDMS, the gain and its spread over seeds (sample std of the per-seed gains), the
    levels' own spreads, the LK / HC / EC drops; `holds` asks gain >= 1 and gain > 2 x the gain's
    spread with LK, HC and EC (where measured) within 1 point; `holds_over_level_spread` asks the
    gain to clear twice the larger spread of the IL and RL levels instead (seed-to-seed differences
    of IL included)."""
    gain = np.array([r["pdms_rl"] - r["pdms_il"] for r in rows])
    gain_spread = seed_spread(gain)
    level_spread = max(seed_spread([r[f"pdms_{k}"] for r in rows]) for k in ("il", "rl"))
    lk = float(np.mean([r["lk_il"] - r["lk_rl"] for r in rows]))
    hc = float(np.mean([r["hc_il"] - r["hc_rl"] for r in rows]))
    measured = all("ec_il" in r for r in rows)
    ec = float(np.mean([r["ec_il"] - r["ec_rl"] for r in rows])) if measured else None
    base = gain.mean() >= 1.0 and lk <= 1.0 and hc <= 1.0 and (ec is None or ec <= 1.0)
    return {
        "bench": "rl_summary",
        "branch": branch,
        "seeds": len(rows),
        "pdms_il": float(np.mean([r["pdms_il"] for r in rows])),
        "pdms_rl": float(np.mean([r["pdms_rl"] for r in rows])),
        "gain": float(gain.mean()),
        "gain_spread": gain_spread,
        "level_spread": level_spread,
        "lk_drop": lk,
        "hc_drop": hc,
        "ec_drop": ec
        if measured
        else f"not measured: no Argoverse 2 logs{f' at {av2}' if av2 else ''} (the synthetic scenes are single frames)",
        "holds": bool(base and gain.mean() > 2 * gain_spread),
        "holds_over_level_spread": bool(base and gain.mean() > 2 * level_spread),
    }


WINDOW = 25  # steps in the running mean of the training reward (16 scenes a step: a single step's mean is noise)


def plot_val_curves(out: str | Path) -> Path:
    """`<out>/val_curves.png`: each RL run's val PDMS and its training batches' noise-free reward (a 25-step running
    mean) against the step, one panel per branch, one colour per seed: whether RL climbs on val or only on the scenes
    it trains on, or wanders within the evaluation noise, is seen here before it is read from the table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for axis, branch in zip(axes, ("fast", "slow"), strict=False):
        logs = sorted(Path(out, branch).glob("seed*/rl*/log.csv"))
        for colour, log in zip(plt.cm.tab10.colors * 3, logs, strict=False):
            rows = list(csv.DictReader(log.open()))
            val = [(int(float(r["step"])), 100 * float(r["val_PDMS"])) for r in rows if r.get("val_PDMS")]
            train = [
                (int(float(r["step"])), 100 * float(r["reward_deterministic"]))
                for r in rows
                if r.get("reward_deterministic")
            ]
            if val:
                axis.plot(*zip(*val, strict=False), "o-", color=colour, label=f"{log.parts[-3]} {log.parts[-2]} val")
            if len(train) >= WINDOW:
                steps, reward = zip(*train, strict=False)
                axis.plot(
                    steps[WINDOW - 1 :],
                    np.convolve(reward, np.ones(WINDOW) / WINDOW, "valid"),
                    ":",
                    color=colour,
                    alpha=0.6,
                    label=f"{log.parts[-3]} {log.parts[-2]} train",
                )
        axis.set(title=f"{branch} branch", xlabel="RL step", ylabel="PDMS %")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    fig.tight_layout()
    path = Path(out, "val_curves.png")
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
