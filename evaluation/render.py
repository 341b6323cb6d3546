"""`navplan render`: a bird's-eye PNG of one scene with baseline plans, their rollouts, their
scores and collisions (`envs.rendering`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from navplan.core.object_spec import SpecError
from navplan.envs.rendering import drawn_plan, render_scene, write_png
from navplan.evaluation.cli.commands import Command, add_scenes_argument
from navplan.scoring.cache import ScoringCache
from navplan.scoring.planning.baselines import constant_velocity_plan, human_plan, pdm_closed_plan
from navplan.scoring.scorer import score
from navplan.sources.catalog import open_source

PLANNERS = ("constant_velocity", "human", "pdm_closed", "none")


def baseline_plan(name: str, cache: ScoringCache, version: str) -> np.ndarray | None:
    if name not in PLANNERS:
        raise SpecError(f"unknown plan {name!r}; known: {list(PLANNERS)}")
    if name == "constant_velocity":
        return constant_velocity_plan(cache.scene)
    if name == "human":
        if cache.scene.human_future is None:
            raise ValueError(f"scene {cache.scene.token!r} has no human future to replay")
        return human_plan(cache.scene)[:8]
    if name == "pdm_closed":
        return pdm_closed_plan(cache, version)
    return None


def run_render(scenes: str, token: str | None, planners: Sequence[str], out: str, version: str = "v1") -> int:
    source = open_source(scenes)
    index = 0 if token is None else source.index_of(token)
    cache = ScoringCache(source.scene(index))
    drawn = []
    for name in planners:
        plan = baseline_plan(name, cache, version)
        if plan is None:
            continue
        scores = score(cache, plan[None], version)
        drawn.append(drawn_plan(name, plan, scores))
        print(f"{cache.scene.token}: {name} {'PDMS' if version == 'v1' else 'EPDMS'} = {scores.reward[0]:.4f}")
    write_png(render_scene(cache, drawn, score_name="PDMS" if version == "v1" else "EPDMS"), out)
    print(f"wrote {out}")
    return 0


def _arguments(parser) -> None:
    add_scenes_argument(parser)
    parser.add_argument("--token", default=None, help="scene token (default: the first scene)")
    parser.add_argument(
        "--plan",
        nargs="+",
        default=["constant_velocity"],
        help="constant_velocity | human | pdm_closed | none (one or more)",
    )
    parser.add_argument("--version", choices=("v1", "v2"), default="v1")
    parser.add_argument("--out", default="results/scene.png", help="PNG path")


COMMAND = Command(
    "write a bird's-eye PNG of a scene with baseline plans, their rollouts and scores",
    _arguments,
    lambda args: run_render(args.scenes, args.token, args.plan, args.out, args.version),
)
