"""The one table of NAVSIM's metrics, the registry the scorer is built from, and the one aggregation
into PDMS (v1.1) / EPDMS (v2.2).

Each `Metric` names the measure that computes it per plan (`scoring.metrics.MEASURES`, as Waymax's
metric registry maps a name to its metric object), its role and weight per version, and whether it
may be undefined. The per-plan metric pass, the `Scores` fields, the env's `info`, the benchmark's
columns and the learned scorer's heads are all derived from `METRICS`, and every aggregation (the
scorer, PDM-Closed's proposal scoring, the RL reward with its own weights, the learned meta-score)
calls `aggregate`, as NAVSIM's `PDMScorer._aggregate_scores` is the one place upstream.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from navplan.data.constants import (
    WEIGHT_COMFORT,
    WEIGHT_EXTENDED_COMFORT,
    WEIGHT_HISTORY_COMFORT,
    WEIGHT_LANE_KEEPING,
    WEIGHT_PROGRESS,
    WEIGHT_TTC,
)

VERSIONS = ("v1", "v2")
MULTIPLIER, WEIGHTED, REPORTED = "multiplier", "weighted", "reported"
"""A metric's role in a version: a factor of the product, a term of the weighted mean, or scored and
reported but not aggregated (DDC in v1.1)."""


@dataclass(frozen=True)
class Metric:
    name: str
    """Our short name, as NAVSIM's leaderboard prints it."""
    upstream: str
    """The field NAVSIM's `PDMResults` gives it."""
    roles: Mapping[str, str]
    """version -> MULTIPLIER, WEIGHTED or REPORTED; a version not named does not define the metric."""
    weights: Mapping[str, float] = field(default_factory=dict)
    """version -> its weight in the weighted mean, where its role is WEIGHTED."""
    measure: str | None = None
    """The measure of `scoring.metrics.MEASURES` that gives its per-plan value in the metric pass, under
    `per_plan` (EP's is its raw progress, which the aggregation normalises across the plans and
    PDM-Closed); None where one rollout is not enough (EC compares two frames' plans)."""
    optional: bool = False
    """Undefined (NaN) in some frames; it then leaves the weighted mean with its weight (EC without a
    previous frame: EPDMS over 14 instead of 16)."""
    per_plan: str = ""
    """The metric pass's key for it (its name unless given)."""

    @property
    def key(self) -> str:
        return self.per_plan or self.name


METRICS: tuple[Metric, ...] = (
    Metric("NC", "no_at_fault_collisions", {"v1": MULTIPLIER, "v2": MULTIPLIER}, measure="no_at_fault_collisions"),
    Metric("DAC", "drivable_area_compliance", {"v1": MULTIPLIER, "v2": MULTIPLIER}, measure="drivable_area"),
    Metric("DDC", "driving_direction_compliance", {"v1": REPORTED, "v2": MULTIPLIER}, measure="driving_direction"),
    Metric("TLC", "traffic_light_compliance", {"v2": MULTIPLIER}, measure="traffic_lights"),
    Metric(
        "EP",
        "ego_progress",
        {"v1": WEIGHTED, "v2": WEIGHTED},
        {"v1": WEIGHT_PROGRESS, "v2": WEIGHT_PROGRESS},
        measure="raw_progress",
        per_plan="raw_progress",
    ),
    Metric(
        "TTC",
        "time_to_collision_within_bound",
        {"v1": WEIGHTED, "v2": WEIGHTED},
        {"v1": WEIGHT_TTC, "v2": WEIGHT_TTC},
        measure="time_to_collision",
    ),
    Metric("C", "comfort", {"v1": WEIGHTED}, {"v1": WEIGHT_COMFORT}, measure="comfort"),
    Metric("LK", "lane_keeping", {"v2": WEIGHTED}, {"v2": WEIGHT_LANE_KEEPING}, measure="lane_keeping"),
    Metric("HC", "history_comfort", {"v2": WEIGHTED}, {"v2": WEIGHT_HISTORY_COMFORT}, measure="history_comfort"),
    Metric("EC", "two_frame_extended_comfort", {"v2": WEIGHTED}, {"v2": WEIGHT_EXTENDED_COMFORT}, optional=True),
)
AGGREGATE = {"v1": "PDMS", "v2": "EPDMS"}
"""The headline score of each version."""

METRIC_NAMES = tuple(metric.name for metric in METRICS)
ALL_SCORES = METRIC_NAMES + tuple(AGGREGATE.values())
"""Every sub-score and both aggregates, the fields of `Scores`."""
MEASURED = {v: tuple(m for m in METRICS if v in m.roles and m.measure is not None) for v in VERSIONS}
"""Per version, the metrics the per-plan pass computes, in table order."""
DEFINED = {v: frozenset(m.name for m in METRICS if v in m.roles) for v in VERSIONS}
"""Per version, the names of the metrics it defines."""


_MULTIPLIERS = {v: tuple(m.name for m in METRICS if m.roles.get(v) == MULTIPLIER) for v in VERSIONS}
_TERMS = {v: tuple((m.name, m.weights[v], m.optional) for m in METRICS if m.roles.get(v) == WEIGHTED) for v in VERSIONS}
"""Per version, built once: every score call aggregates (the scorer is the hot path)."""


def check_version(version: str) -> None:
    if version not in VERSIONS:
        raise ValueError(f"version must be 'v1' or 'v2', got {version!r}")


def metric_names(version: str, optional: bool = True) -> tuple[str, ...]:
    """The sub-scores a version defines, in table order (without the optional ones if asked)."""
    return tuple(m.name for m in METRICS if version in m.roles and (optional or not m.optional))


def score_names(version: str) -> tuple[str, ...]:
    """The sub-scores a version defines and its aggregate: the columns NAVSIM reports."""
    return metric_names(version) + (AGGREGATE[version],)


def multipliers(version: str) -> tuple[str, ...]:
    return _MULTIPLIERS[version]


def weighted_terms(version: str) -> dict[str, float]:
    """name -> weight of the weighted mean's terms, NAVSIM's weights."""
    return {name: weight for name, weight, _ in _TERMS[version]}


def multiplier_of(values: Mapping, version: str):
    """The product of the version's multiplicative metrics."""
    product = 1.0
    for name in _MULTIPLIERS[version]:
        product = product * values[name]
    return product


def aggregate(values: Mapping, version: str, weights: Mapping[str, float] | None = None, multiplier=None):
    """PDMS / EPDMS: the product of the multipliers times the weighted mean of the weighted terms.

    `values` maps names to arrays (numpy or torch) of one shape; `weights` overrides NAVSIM's (an RL
    reward with progress weight 10); `multiplier`: `multiplier_of(values, version)` where the caller
    has it already. An optional term absent from `values` is left out; where it is NaN it leaves the
    mean with its weight."""
    check_version(version)
    numerator, denominator = 0.0, 0.0
    for name, weight, optional in _TERMS[version]:
        if weights is not None:
            weight = weights.get(name, weight)
        if optional:
            if name not in values:
                continue
            value = np.asarray(values[name])
            defined = ~np.isnan(value)
            numerator = numerator + weight * np.where(defined, value, 0.0)
            denominator = denominator + np.where(defined, weight, 0.0)
        else:
            numerator = numerator + weight * values[name]
            denominator = denominator + weight
    return (multiplier_of(values, version) if multiplier is None else multiplier) * numerator / denominator
