"""How much caution the metric buys: PDMS of a planner's own plans with every pose's position
scaled by s about the ego (s < 1: the same path driven slower; headings kept), one row per scale.

Why: an imitation planner drives at the logged human's pace, but the human saw the future (which
lead will brake, when the pedestrian behind the parked cars steps out) and the observation does
not. On scenes the planner never imitated it scores higher a little slower, and this one-parameter
sweep measures by how much: a floor on what RL on PDMS can find, and the direction it should take.
On the planner's own training scenes the curve is flatter (it has learnt their hidden futures),
which is why the `evaluated-plan` RL recipe trains on `synthetic-rl`. With `decel_limit` the
slowdown is eased in (`comfort_scaled_plans`): scaling every position brakes at once, which NAVSIM's
LQR turns into decelerations past nuPlan's comfort bound (v2 HC, `--v2`), where the eased one keeps it.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from navplan.core.atomic import atomic_path, write_json
from navplan.core.object_spec import SpecError
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.cli.commands import Command, add_scenes_argument, positive_int, print_json, run_command
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.diffusion import scaled_plans
from navplan.policies.planner import DiffusionPlanner
from navplan.scoring.scorer import score_many

SCALES = (0.7, 0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1)
SCORES = ("PDMS", "NC", "DAC", "EP", "TTC", "C")
V2_SCORES = ("HC", "EPDMS")
"""With `v2`: what a slowdown costs outside PDMS (history comfort: the logged past joined to the rollout)."""


def _source(scenes: str, limit: int | None) -> tuple[list, dict]:
    """(cache entries, stacked observations) of a scene source, built once for every planner."""
    cache = scene_cache(scenes, OBSERVATION, limit)
    entries = [cache.get(i) for i in range(len(cache))]
    return entries, stack_observations([e.observation for e in entries])


def _sweep(
    planner: str,
    scenes: str,
    source: tuple[list, dict],
    scales: Sequence[float],
    v2: bool = False,
    decel_limit: float = 0.0,
) -> dict:
    entries, obs = source
    plans = DiffusionPlanner.load(planner).plan_in_batches(obs)
    speeds = np.hypot(obs["ego_status"][:, 4], obs["ego_status"][:, 5])
    rows = []
    for scale in scales:
        groups = [
            (e.cache, p[None])
            for e, p in zip(entries, scaled_plans(plans, float(scale), speeds, decel_limit), strict=False)
        ]
        row = {"scale": float(scale), **_means(score_many(groups, "v1"), SCORES)}
        rows.append({**row, **_means(score_many(groups, "v2"), V2_SCORES)} if v2 else row)
    best = max(rows, key=lambda row: row["PDMS"])
    unscaled = next((row for row in rows if row["scale"] == 1.0), None)
    return {
        "planner": planner,
        "scenes": scenes,
        "n": len(entries),
        "version": "v1",
        "decel_limit": decel_limit,
        "rows": rows,
        "best_scale": best["scale"],
        "gain_at_best": best["PDMS"] - unscaled["PDMS"] if unscaled else None,
    }


def _means(results: Sequence, names: Sequence[str]) -> dict[str, float]:
    return {name: float(np.mean([getattr(r, name)[0] for r in results])) for name in names}


def calibrated(sweeps: Sequence[dict], choose_on: str) -> list[dict]:
    """Per planner: the scale best on `choose_on` applied to its other sources, and its PDMS gain there
    over the unscaled plans (a one-number calibration fitted on one split, measured on another)."""
    chosen = {s["planner"]: s["best_scale"] for s in sweeps if s["scenes"] == choose_on}
    out = []
    for sweep in sweeps:
        if sweep["scenes"] == choose_on or sweep["planner"] not in chosen:
            continue
        rows = {row["scale"]: row for row in sweep["rows"]}
        if 1.0 not in rows:
            raise ValueError("a calibration is measured against the unscaled plans: include the scale 1.0")
        scale = chosen[sweep["planner"]]
        out.append(
            {
                "planner": sweep["planner"],
                "scenes": sweep["scenes"],
                "scale": scale,
                "PDMS": rows[scale]["PDMS"],
                "gain": rows[scale]["PDMS"] - rows[1.0]["PDMS"],
                "NC_gain": rows[scale]["NC"] - rows[1.0]["NC"],
            }
        )
    return out


def plot_sweep(results: Sequence[dict], path: str | Path) -> Path:
    """PDMS, NC and EP against the scale: one colour per planner, one line style per scene source."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    planners = list(dict.fromkeys(result["planner"] for result in results))
    sources = list(dict.fromkeys(result["scenes"] for result in results))
    colours = plt.cm.tab10.colors
    styles = ("-", "--", ":", "-.")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for result in results:
        colour = colours[planners.index(result["planner"]) % len(colours)]
        style = styles[sources.index(result["scenes"]) % len(styles)]
        scales = [row["scale"] for row in result["rows"]]
        for axis, name in zip(axes, ("PDMS", "NC", "EP"), strict=False):
            axis.plot(
                scales,
                [100 * row[name] for row in result["rows"]],
                marker="o",
                ms=3,
                ls=style,
                color=colour,
                label=f"{'/'.join(Path(result['planner']).parts[-3:-1])} on {result['scenes']}",
            )
    for axis, name in zip(axes, ("PDMS", "NC", "EP"), strict=False):
        axis.axvline(1.0, color="grey", lw=0.8, ls=":")
        axis.set(xlabel="speed scale of the plan", ylabel=f"{name} %", title=name)
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def run_speed_scale(
    planners: Sequence[str],
    scenes: Sequence[str],
    scales: Sequence[float] = SCALES,
    out: str = "results/speed_scale.json",
    limit: int | None = None,
    choose_on: str | None = None,
    v2: bool = False,
    decel_limit: float = 0.0,
) -> dict:
    """Every planner on every scene source; with `choose_on` (one of `scenes`) also the calibration
    chosen there and measured on the others; with `v2` each row also holds v2's HC and EPDMS; with
    `decel_limit` the scale is eased in (`scaled_plans`);
    `<out>` (JSON) and the plot beside it (`.png`)."""
    if not scales:
        raise ValueError("give at least one speed scale")
    if choose_on is not None and choose_on not in scenes:
        raise ValueError(f"--choose-on {choose_on!r} must be one of the scene sources {list(scenes)}")
    sweeps = []
    for source_name in scenes:
        source = _source(source_name, limit)
        sweeps += [_sweep(planner, source_name, source, scales, v2, decel_limit) for planner in planners]
    summary = {
        "sweeps": sweeps,
        **({"calibrated": calibrated(sweeps, choose_on), "choose_on": choose_on} if choose_on else {}),
    }
    write_json(Path(out), summary)
    plot_sweep(sweeps, Path(out).with_suffix(".png"))
    return summary


def _arguments(parser) -> None:
    parser.add_argument("planners", nargs="+", help="saved planner folders")
    add_scenes_argument(parser, default=["synthetic-val"], nargs="+")
    parser.add_argument("--scales", default=None, help="comma-separated speed scales (default 0.7 to 1.1)")
    parser.add_argument(
        "--choose-on",
        default=None,
        metavar="SOURCE",
        help="also: the scale best on this source, measured on the others",
    )
    parser.add_argument("--limit", type=positive_int, default=None, help="only the first N scenes of each source")
    parser.add_argument(
        "--v2", action="store_true", help="also score v2: each row gains HC (history comfort) and EPDMS"
    )
    parser.add_argument(
        "--decel-limit",
        type=float,
        default=0.0,
        metavar="M_S2",
        help="ease the change of pace in within this many m/s² (the plan never brakes harder than it did); 0: "
        "positions x s",
    )
    parser.add_argument(
        "--out", default="results/speed_scale.json", help="JSON (the plot is written beside it as .png)"
    )


def _run(args) -> int:
    try:
        scales = SCALES if args.scales is None else [float(v) for v in args.scales.split(",")]
    except ValueError:
        raise SpecError(f"--scales must be comma-separated numbers, got {args.scales!r}") from None
    result = run_speed_scale(
        args.planners, args.scenes, scales, args.out, args.limit, args.choose_on, args.v2, args.decel_limit
    )
    for sweep in result["sweeps"]:
        print_json({k: sweep[k] for k in ("planner", "scenes", "n", "best_scale", "gain_at_best")})
    for row in result.get("calibrated", []):
        print_json({"calibrated_on": args.choose_on, **row})
    return 0


COMMAND = Command("PDMS of saved planners' plans driven slower or faster: how much caution buys", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.speed_scale")


if __name__ == "__main__":
    sys.exit(main())
