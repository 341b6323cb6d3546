"""Where a `score()` call's time goes: microseconds per plan by stage, for K = 1, 64 and 256 plans
and both versions, on the committed bench scene (one thread).

Each stage is the library function the scorer calls for it, wrapped here for the run (exclusive
time: a stage's time leaves out the stages it calls); "aggregation and checks" is the rest of the
call (input checks, EP's normalisation, PDMS / EPDMS, building `Scores`). Writes the JSON and the
Markdown table: `python -m experiments.scorer_profile --out docs/results/scorer_profile.json
--markdown docs/scorer_profile.md`.
"""

from __future__ import annotations

from experiments.one_thread import THREADS  # first: the thread limits, before numpy or numba load

# isort: split

import sys
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

from experiments.bench import BENCH_SCENE_SHA256, cpu_model, load_bench_scene, plan_pool
from navplan.core.atomic import write_json
from navplan.evaluation.cli.commands import Command, run_command
from navplan.scoring import metrics, scorer
from navplan.scoring.cache import ScoringCache
from navplan.scoring.simulation import rollout

STAGES = {  # stage -> the (module, function) the scorer calls for it
    "interpolation": [(rollout, "plans_to_reference")],
    "lqr_fit": [(rollout, "fit_profiles")],
    "lqr_rollout": [(rollout, "_rollout")],
    "ego_boxes": [(metrics, "ego_boxes")],
    "drivable_area": [(metrics, "ego_area")],
    "collisions": [(metrics, "no_at_fault_collisions")],
    "ttc": [(metrics, "time_to_collision")],
    "dac": [(metrics, "drivable_area_compliance")],
    "ddc": [(metrics, "driving_direction_compliance")],
    "progress": [(metrics, "raw_progress")],
    "comfort": [(metrics, "is_comfortable_v1"), (metrics, "is_comfortable_v2")],
    "lane_keeping": [(metrics, "lane_keeping")],
    "traffic_lights": [(metrics, "traffic_light_compliance")],
    "extended_comfort": [(scorer, "extended_comfort")],
}
REST = "aggregation"
LABELS = {
    "interpolation": "plan to 10 Hz reference (interpolation)",
    "lqr_fit": "LQR velocity and curvature fit",
    "lqr_rollout": "LQR tracking on the bicycle model",
    "ego_boxes": "ego boxes",
    "drivable_area": "drivable area: point tests and area flags",
    "collisions": "collisions (NC)",
    "ttc": "time to collision (TTC)",
    "dac": "DAC",
    "ddc": "DDC",
    "progress": "progress along the centreline (EP)",
    "comfort": "comfort (C, HC)",
    "lane_keeping": "lane keeping (LK)",
    "traffic_lights": "traffic lights (TLC)",
    "extended_comfort": "extended comfort (EC)",
    REST: "aggregation and checks (EP normaliser, PDMS / EPDMS, inputs)",
}


@contextmanager
def timed_stages():
    """Wrap every stage's function; yields the Counter of exclusive seconds per stage."""
    seconds: Counter = Counter()
    children = [0.0]  # the time spent in wrapped calls below the current one
    originals = []

    def wrap(name, function):
        def timed(*args, **kwargs):
            outer = children[0]
            children[0] = 0.0
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                seconds[name] += elapsed - children[0]
                children[0] = outer + elapsed

        return timed

    for name, targets in STAGES.items():
        for module, attribute in targets:
            originals.append((module, attribute, getattr(module, attribute)))
            setattr(module, attribute, wrap(name, getattr(module, attribute)))
    try:
        yield seconds
    finally:
        for module, attribute, function in originals:
            setattr(module, attribute, function)


def profile(ks=(1, 64, 256), min_seconds: float = 2.0) -> dict:
    scene = load_bench_scene()
    cache = ScoringCache(scene)
    rows = []
    for version in ("v1", "v2"):
        for k in ks:
            pool = plan_pool(scene, k)

            def call(plans, version=version):
                return scorer.score(cache, plans, version, previous_plans=plans if version == "v2" else None)

            call(pool[0])  # warm: PDM-Closed, numba
            with timed_stages() as seconds:
                calls, start = 0, time.perf_counter()
                while calls < 3 or time.perf_counter() - start < min_seconds:
                    call(pool[calls % len(pool)])
                    calls += 1
                total = time.perf_counter() - start
            stages = {name: seconds[name] / calls / k * 1e6 for name in STAGES if name in seconds}
            stages[REST] = total / calls / k * 1e6 - sum(stages.values())
            rows.append(
                {
                    "version": version,
                    "k": k,
                    "us_per_plan": round(total / calls / k * 1e6, 2),
                    "plans_per_s": round(calls * k / total, 1),
                    "stages_us_per_plan": {name: round(value, 2) for name, value in stages.items()},
                }
            )
    return {
        "bench_scene_sha256": BENCH_SCENE_SHA256,
        "agents": scene.num_agents,
        "cpu": cpu_model(),
        "threads": THREADS,
        "note": "timed with every stage wrapped, so a little slower than make bench's untouched calls",
        "rows": rows,
    }


def markdown(result: dict, command: str) -> str:
    """The profile as a Markdown page: one table, stages down, (version, K) across."""
    rows = result["rows"]
    names = list(dict.fromkeys(name for row in rows for name in row["stages_us_per_plan"]))
    head = "| stage (us per plan) | " + " | ".join(f"{r['version']} K={r['k']}" for r in rows) + " |"
    lines = [
        "# Scorer profile",
        "",
        f"Microseconds per plan in each stage of one `score()` call on the bench scene ({result['agents']} agents),",
        f"one thread ({result['cpu']}). Written by `{command}`",
        "(the figures: `docs/results/scorer_profile.json`). Timed with every stage wrapped in a timer,",
        "so the totals run above `make bench`'s untouched calls (up to about twice, on a slow host): read",
        "the shares of the stages, and `make bench` for throughput.",
        "",
        head,
        "|---|" + "---:|" * len(rows),
    ]
    for name in names:
        cells = [f"{r['stages_us_per_plan'][name]:.1f}" if name in r["stages_us_per_plan"] else "" for r in rows]
        lines.append(f"| {LABELS[name]} | " + " | ".join(cells) + " |")
    lines.append("| **total** | " + " | ".join(f"**{r['us_per_plan']:.1f}**" for r in rows) + " |")
    lines.append("| plans per second | " + " | ".join(f"{r['plans_per_s']:,.0f}" for r in rows) + " |")
    lines += [
        "",
        "What holds each column: at K = 1 a call pays its fixed costs for one plan (the compiled kernels'",
        "dispatch, array set-up, the aggregation's small numpy operations; v2 rolls out the previous frame's",
        "plan for EC too). From K = 64 on, the per-plan work is what is left: the map's point tests (about",
        "250 points a plan against the polygons near them), the LQR rollout (a sequential 40-step loop per",
        "plan) and, in v2, lane keeping's distance of 41 box centres to the centreline. Every stage is",
        "compiled and linear in the plans, so throughput is flat from K = 64 to K = 256.",
        "",
    ]
    return "\n".join(lines)


def _arguments(parser) -> None:
    parser.add_argument("--out", default="results/scorer_profile.json", help="JSON file to write")
    parser.add_argument("--markdown", default=None, help="also write the Markdown table here")
    parser.add_argument("--seconds", type=float, default=2.0, help="timed seconds per (version, K)")


def _run(args) -> int:
    result = profile(min_seconds=args.seconds)
    write_json(Path(args.out), result)
    if args.markdown:
        command = f"python -m experiments.scorer_profile --out {args.out} --markdown {args.markdown}"
        Path(args.markdown).write_text(markdown(result, command))
    for row in result["rows"]:
        print(row)
    return 0


COMMAND = Command("microseconds per plan by scorer stage, K = 1, 64, 256, v1 and v2", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.scorer_profile")


if __name__ == "__main__":
    sys.exit(main())
