"""`score(scene, plans, version)`: NAVSIM's PDMS (v1.1) and per-frame EPDMS (v2.2) for K plans.

Each plan is scored as NAVSIM scores it, in a batch with the PDM-Closed reference only (that pair
sets EP's normaliser), so a plan's score does not depend on the other plans it is batched with.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import field, make_dataclass

import numpy as np

from navplan.core.arrays import real_array
from navplan.data.constants import PLAN_INTERVAL_S, PLAN_POSES
from navplan.data.geometry import ego_boxes
from navplan.data.scene import Scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.comfort import is_comfortable_v1
from navplan.scoring.extended_comfort import extended_comfort
from navplan.scoring.metric_table import (
    AGGREGATE,
    ALL_SCORES,
    DEFINED,
    MEASURED,
    aggregate,
    check_version,
    metric_names,
    multiplier_of,
    score_names,
)
from navplan.scoring.metrics import plan_metrics
from navplan.scoring.progress import ego_progress
from navplan.scoring.simulation.reference import plans_to_reference, plans_to_reference_many
from navplan.scoring.simulation.rollout import simulate_plans, simulate_references
from navplan.scoring.traffic.parameters import NON_REACTIVE, REACTIVE, check_traffic_agents
from navplan.scoring.traffic.reactive import PlanAgents

SCORER_VERSION = "navsim-v1.1+v2.2/navplan-1"
"""Bumped whenever a score changes: stored scoring caches and fingerprints of scored outputs carry it."""
SUBSCORES = ALL_SCORES
V1_NAMES = score_names("v1")
V2_NAMES = score_names("v2")
FILTERED = metric_names("v2", optional=False)
"""The v2 sub-scores the human filter sets to 1 where the logged human fails them too."""


def _nan(k: int) -> np.ndarray:
    return np.full(k, np.nan)


class _ScoresMethods:
    """What `Scores` adds to its fields."""

    @property
    def reward(self) -> np.ndarray:
        """The headline score of the version: PDMS (v1) or per-frame EPDMS (v2)."""
        return getattr(self, AGGREGATE[self.version])

    def row(self, i: int) -> dict[str, float]:
        return {name: float(getattr(self, name)[i]) for name in SUBSCORES}

    def __len__(self) -> int:
        return len(self.raw_progress)


Scores = make_dataclass(
    "Scores",
    [
        ("version", str),
        *((name, np.ndarray) for name in ALL_SCORES),
        ("raw_progress", np.ndarray, field(repr=False)),
        ("states", np.ndarray, field(repr=False)),  # [K, 41, 11] simulated rollouts
        ("collision_step", np.ndarray | None, field(default=None, repr=False)),  # [K] first at-fault step, inf if none
    ],
    bases=(_ScoresMethods,),
    frozen=True,
)
Scores.__module__ = __name__  # pickles by name (Ray, worker processes)
Scores.__doc__ = """Sub-scores per plan, fractions in [0, 1], one field per name of `metric_table.ALL_SCORES` (the
table's metrics, then PDMS and EPDMS); NaN where the version does not define one (TLC, LK, HC, EC,
EPDMS in v1; C, PDMS in v2; EC without a previous plan)."""


Plans = np.ndarray | list


def check_plans(plans: Plans, name: str = "plans", poses: int | None = PLAN_POSES) -> np.ndarray:
    """[K, poses, 3] finite float64 plans (any number of poses if `poses` is None: a vocabulary at
    10 Hz), or a ValueError naming what is wrong."""
    array = real_array(plans, name)
    if array.ndim == 2:
        array = array[None]
    wanted = "N" if poses is None else poses
    if array.ndim != 3 or array.shape[2] != 3 or array.shape[1] < 1 or poses not in (None, array.shape[1]):
        raise ValueError(f"{name}: expected shape [K, {wanted}, 3] (x, y, heading per pose), got {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(f"{name}: non-finite value (NaN or inf) at index {tuple(int(i) for i in bad)}")
    return array


def score(
    scene: Scene | ScoringCache,
    plans: Plans,
    version: str = "v1",
    previous_plans: Plans | None = None,
    human_filter: bool = True,
    traffic_agents: str = NON_REACTIVE,
) -> Scores:
    """Score plans [K, 8, 3] (ego frame, 0.5 s apart: NAVSIM's `Trajectory`) on one scene.

    `previous_plans` [K, N, 3] are the plans made at the previous frame, in that frame's ego frame;
    with them v2 computes EC and weighs EPDMS over 16, else EC is NaN and EPDMS is over 14.
    `traffic_agents="reactive"` (v2): vehicles follow their lanes with IDM and react to each plan's
    own simulated ego, as NAVSIM v2.2's reactive policy; by default agents replay their logs.
    """
    check_version(version)
    reactive = check_traffic_agents(traffic_agents, version) == REACTIVE
    cache = scene if isinstance(scene, ScoringCache) else ScoringCache(scene)
    plans = check_plans(plans)
    states = simulate_plans(plans, cache.initial_state, cache.scene.timestamp_us)
    plan_agents = cache.traffic.plan_agents(states) if reactive else None
    metrics = plan_metrics(states, cache.context(version), version, plan_agents=plan_agents)
    ec = _extended_comfort(cache, states, previous_plans) if version == "v2" else None
    return _aggregate(
        [cache], [metrics], states, version, ec, human_filter, None if plan_agents is None else [plan_agents]
    )


def score_many(
    groups: Sequence[tuple[Scene | ScoringCache, Plans]],
    version: str = "v1",
    human_filter: bool = True,
    traffic_agents: str = NON_REACTIVE,
) -> list[Scores]:
    """Score plans on several scenes: [(scene, plans [K_i, N, 3]), ...] -> one `Scores` per scene,
    equal to `score(scene, plans)` for each (`score_batch`, split by scene)."""
    scores, bounds = score_batch(groups, version, human_filter, traffic_agents)
    return [] if scores is None else [_rows(scores, a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=False)]


def score_batch(
    groups: Sequence[tuple[Scene | ScoringCache, Plans]],
    version: str = "v1",
    human_filter: bool = True,
    traffic_agents: str = NON_REACTIVE,
) -> tuple[Scores | None, np.ndarray]:
    """The plans of several scenes scored as one batch: (`Scores` of every plan, scene after scene,
    and the bounds [S + 1] of each scene's rows; None for no scenes). One rollout, one comfort pass
    and one aggregation for all plans: only the metrics that read a scene's map and agents run
    scene by scene (what a vector env over distinct scenes needs)."""
    check_version(version)
    reactive = check_traffic_agents(traffic_agents, version) == REACTIVE
    caches = [scene if isinstance(scene, ScoringCache) else ScoringCache(scene) for scene, _ in groups]
    plans = [check_plans(p, f"plans of scene {c.scene.token!r}") for c, (_, p) in zip(caches, groups, strict=False)]
    if not plans:
        return None, np.zeros(1, np.int64)
    states, bounds = rollout_many(caches, plans)
    comfort = is_comfortable_v1(states) if version == "v1" else None
    coords = ego_boxes(states)
    spans = list(zip(caches, bounds[:-1], bounds[1:], strict=False))
    plan_agents = [c.traffic.plan_agents(states[a:b]) for c, a, b in spans] if reactive else None
    metrics = [
        plan_metrics(
            states[a:b],
            c.context(version),
            version,
            None if comfort is None else comfort[a:b],
            coords[a:b],
            plan_agents=None if plan_agents is None else plan_agents[i],
        )
        for i, (c, a, b) in enumerate(spans)
    ]
    return _aggregate(caches, metrics, states, version, None, human_filter, plan_agents), bounds


def scores_of(
    cache: ScoringCache,
    metrics: dict,
    states: np.ndarray,
    version: str,
    ec: np.ndarray | None = None,
    human_filter: bool = True,
    plan_agents: PlanAgents | None = None,
) -> Scores:
    """`Scores` of plans on one scene from their per-plan `metrics` (`plan_metrics`) and rollouts:
    the EP normaliser, the human filter and the aggregation `score` applies, for callers that share
    a rollout between versions (vocabulary scoring); `plan_agents`: each plan's own agents where
    traffic reacts (`PlanAgents`)."""
    return _aggregate(
        [cache], [metrics], states, version, ec, human_filter, None if plan_agents is None else [plan_agents]
    )


def _rows(scores: Scores, start: int, stop: int) -> Scores:
    """The plans [start, stop) of a batch's scores."""
    return Scores(
        version=scores.version,
        **{name: getattr(scores, name)[start:stop] for name in ALL_SCORES},
        raw_progress=scores.raw_progress[start:stop],
        states=scores.states[start:stop],
        collision_step=scores.collision_step[start:stop],
    )


def rollout_many(caches: Sequence[ScoringCache], plans: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """One LQR rollout for the checked plans [K_i, N, 3] of several scenes: states [sum K_i, 41, 11]
    and the bounds [S + 1] of each scene's rows, equal to `simulate_plans` scene by scene."""
    egos = np.concatenate(
        [np.broadcast_to(c.initial_state, (len(p), len(c.initial_state))) for c, p in zip(caches, plans, strict=False)]
    )
    t0 = np.concatenate(
        [np.full(len(p), c.scene.timestamp_us, dtype=np.int64) for c, p in zip(caches, plans, strict=False)]
    )
    horizon = max(p.shape[1] for p in plans)
    if all(p.shape[1] == horizon for p in plans):
        references = plans_to_reference_many(np.concatenate(plans), egos, t0)
    else:  # plans of different lengths: interpolate scene by scene
        references = np.concatenate(
            [plans_to_reference(p, c.ego, c.scene.timestamp_us) for c, p in zip(caches, plans, strict=False)]
        )
    return simulate_references(references, egos), np.cumsum([0] + [len(p) for p in plans])


def _extended_comfort(cache: ScoringCache, states: np.ndarray, previous_plans: Plans | None) -> np.ndarray:
    """v2's EC against the previous frame's plans, NaN without them."""
    k = len(states)
    if previous_plans is None:
        return _nan(k)
    previous = check_plans(previous_plans, "previous_plans")
    if previous.shape[0] != k:
        raise ValueError(f"previous_plans: expected {k} plans to pair with plans, got {previous.shape[0]}")
    if cache.previous_frame is None:
        raise ValueError(f"scene {cache.scene.token!r} has no previous ego state, so EC cannot be computed")
    return previous_frame_comfort(cache, states, previous)


def previous_frame_comfort(
    cache: ScoringCache, states: np.ndarray, previous: np.ndarray, interval_s: float = PLAN_INTERVAL_S
) -> np.ndarray:
    """EC of rollouts [K, 41, 11] against plans [K, N, 3] made at the previous frame, simulated from
    its ego state and compared on the instants both cover (NAVSIM: round(dt / 0.1) steps apart)."""
    state, time_us = cache.previous_frame
    prev_states = simulate_plans(previous, state, time_us, interval_s)
    return extended_comfort(states, prev_states, offset=round((cache.scene.timestamp_us - time_us) / 100_000))


def _aggregate(
    caches: Sequence[ScoringCache],
    metrics: Sequence[dict],
    states: np.ndarray,
    version: str,
    ec: np.ndarray | None,
    human_filter: bool,
    plan_agents: Sequence[PlanAgents] | None = None,
) -> Scores:
    """Scores of the plans of several scenes at once: each plan's EP normaliser pairs it with its
    own scene's PDM-Closed reference, and v2's human filter is its scene's. With `plan_agents`
    (each scene's per-plan reactive traffic) PDM-Closed and the human meet reactive traffic too."""
    counts = [len(m["NC"]) for m in metrics]
    m = (
        {name: np.concatenate([part[name] for part in metrics]) for name in metrics[0]}
        if len(metrics) > 1
        else metrics[0]
    )
    if plan_agents is None:
        best = np.repeat([c.reference_best(version) for c in caches], counts)
    else:
        best = np.concatenate([c.reactive_reference_best(obs) for c, obs in zip(caches, plan_agents, strict=True)])
    human_fails = None
    if human_filter and version == "v2":  # v1.1 has no human filter
        fails = [_human_fails(c, plan_agents is not None) for c in caches]
        if any(f is not None for f in fails):
            human_fails = {name: np.repeat([f is not None and f[name] for f in fails], counts) for name in FILTERED}
    return _aggregate_version(m, best, states, version, ec, human_fails)


def _human_fails(cache: ScoringCache, reactive: bool = False) -> dict[str, bool] | None:
    """Which filtered v2 sub-scores the logged human fails in this scene (None for synthetic frames),
    among log-replay or reactive traffic."""
    reference = cache.human_reactive if reactive else cache.human
    if reference is None:
        return None
    human = dict(reference.metrics)
    human["EP"] = np.ones(1)  # scored alone, a plan is its own progress normaliser
    return {name: bool(human[name][0] == 0.0) for name in FILTERED}


def _aggregate_version(
    m: dict, best: np.ndarray, states: np.ndarray, version: str, ec: np.ndarray | None, human_fails: dict | None
) -> Scores:
    """`Scores` of one version from the metric pass `m`, built from the table: EP normalised by the
    best of the plans and PDM-Closed (`best`), v2's `human_fails` (per filtered sub-score, the plans
    whose scene's human fails it: those score 1), EC from two frames, then the version's aggregate."""
    multiplier = multiplier_of(m, version)
    values = {metric.name: m[metric.key] for metric in MEASURED[version]}  # each filtered below is a new array
    values["EP"] = ego_progress(
        m["raw_progress"], multiplier, version, np.maximum(m["raw_progress"] * multiplier, best)
    )
    if human_fails is not None:
        for name in FILTERED:
            values[name] = np.where(human_fails[name], 1.0, values[name])
    nan = _nan(len(states))
    if "EC" in DEFINED[version]:
        values["EC"] = nan if ec is None else ec
    values[AGGREGATE[version]] = aggregate(values, version)  # v2: over 16, or over 14 where EC is NaN
    return Scores(
        version=version,
        **{name: values.get(name, nan) for name in ALL_SCORES},
        raw_progress=m["raw_progress"],
        states=states,
        collision_step=m["collision_step"],
    )
