"""NAVSIM v2.2's two-stage (pseudo-simulation) EPDMS, as `run_pdm_score.main` aggregates navhard.

Stage one scores the logged frames of a scene group (now and 0.5 s before); stage two scores
synthetic follow-up scenes that start where pre-rendered plans ended, 4 s later (each a pair: the
frame at 4 s and the one at 3.5 s). `aggregate_two_stage(rows, mapping)` takes one run's per-token
score rows and its mapping (navsim's `reactive_all_mapping`: `[now, prev, [[now_i, prev_i], ...]]`)
and computes, as navsim's `create_scene_aggregators`, `SceneAggregator`, `compute_final_scores`,
`calculate_individual_mapping_scores` and `calculate_weighted_average_score` do
(github.com/autonomousvision/navsim, `navsim/planning/script/run_pdm_score.py` and
`.../pdm_planner/scoring/scene_aggregator.py`):

- groups kept: those whose first-stage now or prev token was loaded (by default: has a row);
- two-frame comfort (EC) of every (now, prev) pair from their simulated states on the overlap of
  round(dt / 0.1) steps, given to both tokens;
- weights: 1 for stage one; per side of stage two, exp(-d^2 / (2 sigma^2)) of the squared distance
  from the first-stage row's plan endpoint (now side: the now row's; prev side: the prev row's) to
  each follow-up's start, normalised over the side (NaN distances skipped in the sum, a NaN start
  keeps a NaN weight), uniform 1/K when the sum is within `np.isclose` of 0 or NaN;
- per token: score = (NC DAC DDC TLC product) x weighted mean of (EP, TTC, LK, HC, EC) by the row's
  own weight array;
- per group and score column: (S1(now) S2(now) + S1(prev) S2(prev)) / 2 with S2 the weighted mean
  over the follow-ups (rows in row order), the stage means over the 2G stage values, NaN skipped.

Where navsim's own run fails (it catches the first failure, then crashes in the final means), a
`TwoStageError` names the token or group and what navsim raises: an invalid row in a group, a group
token without a row, a scored row no group lists, a group without follow-ups, a token listed twice,
frames that are not 0 < dt < 0.55 s apart, no group at all.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from navplan.data.constants import EC_MAX_FRAME_GAP_S, SIM_DT, TWO_STAGE_SIGMA_SQ
from navplan.scoring.extended_comfort import extended_comfort
from navplan.scoring.simulation.state_index import StateIndex as S

SUBSCORES = (
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "traffic_light_compliance",
    "ego_progress",
    "time_to_collision_within_bound",
    "lane_keeping",
    "history_comfort",
)
SCORE_COLUMNS = SUBSCORES + ("two_frame_extended_comfort", "score")
"""The columns navsim averages: its `PDMResults` sub-scores, the two-frame comfort and the score."""
EC_SLOT = 4  # WeightedMetricIndex.TWO_FRAME_EXTENDED_COMFORT
COMFORT_FIELDS = [S.ACCELERATION_X, S.ACCELERATION_Y, S.HEADING]  # what the two-frame comfort reads


class TwoStageError(ValueError):
    """A two-stage input on which navsim's own `run_pdm_score` fails; the message says where and why."""


def follow_up_weights(end_xy, starts_xy, sigma_sq: float = TWO_STAGE_SIGMA_SQ) -> np.ndarray:
    """navsim's `calculate_pseudo_closed_loop_weights`: Gaussian weights [K] of follow-ups starting at
    [K, 2] against a first-stage plan's endpoint [2]."""
    end = np.asarray(end_xy, dtype=np.float64)
    starts = np.asarray(starts_xy, dtype=np.float64).reshape(-1, 2)
    if len(starts) == 0:
        raise TwoStageError("a group without follow-ups: navsim divides by zero (ZeroDivisionError)")
    d2 = np.array([(end[0] - x) ** 2 + (end[1] - y) ** 2 for x, y in starts])
    weights = np.exp(-d2 / (2 * sigma_sq))
    total = np.nansum(weights)  # pandas' sum skips NaN
    if np.isclose(total, 0.0) or np.isnan(total):
        return np.full(len(weights), 1.0 / len(weights))
    return weights / total


def two_frame_comfort(current: Mapping, previous: Mapping, interval_s: float = SIM_DT) -> float:
    """`SceneAggregator._compute_two_frame_comfort`: EC of a frame's simulated states against the
    previous frame's on the instants both cover."""
    gap = _number(current.get("start_time")) - _number(previous.get("start_time"))
    if not 0 < gap < EC_MAX_FRAME_GAP_S:
        raise TwoStageError(
            f"frames {current.get('token')!r} and {previous.get('token')!r} start {gap} s apart: navsim asserts "
            f"0 < dt < {EC_MAX_FRAME_GAP_S} (AssertionError: Invalid interval {gap})"
        )
    overlap = round(gap / interval_s)
    states = [_states(row) for row in (current, previous)]
    if overlap == 0 or states[0].shape != states[1].shape:
        raise TwoStageError(
            f"frames {current.get('token')!r} and {previous.get('token')!r} leave no common instants: navsim's "
            "comfort asserts equal shapes (AssertionError)"
        )
    current_part, previous_part = states[0][: len(states[0]) - overlap], states[1][overlap:]
    for token, part in ((current.get("token"), current_part), (previous.get("token"), previous_part)):
        if not np.all(np.isfinite(part[:, COMFORT_FIELDS])):
            raise TwoStageError(
                f"token {token!r}: NaN or inf in the simulated accelerations or headings the comfort reads: "
                "navsim's Savitzky-Golay filter refuses them (ValueError)"
            )
    return float(extended_comfort(states[0][None], states[1][None], offset=overlap)[0])


def aggregate_two_stage(
    rows: Sequence[Mapping], mapping: Iterable[Sequence], loaded_tokens: Iterable[str] | None = None
) -> dict:
    """`overall` (stage one, stage two, combined EPDMS), `groups` (per kept group: combined, stage_one,
    stage_two and their four components), `aggregator` (each token's weight and two-frame comfort),
    `final_scores` (each token's EPDMS), `mapping_used`, in navsim's layout, and `summary` (every
    column's stage means); `loaded_tokens` are the tokens navsim's scene loader held (default: every
    token with a row)."""
    table = _index(rows)
    loaded = set(table) if loaded_tokens is None else set(loaded_tokens)
    groups: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for entry in mapping:
        now, prev, pairs = _group(entry)
        if prev in loaded or now in loaded:
            groups[(now, prev)] = pairs
    if not groups:
        raise TwoStageError("no group of the mapping has a loaded token: navsim has nothing to concatenate")
    comfort: dict[str, float] = {}
    weight: dict[str, float] = {}
    for (now, prev), pairs in groups.items():
        for token, c, w in _group_updates(table, now, prev, pairs):
            if token in comfort:
                raise TwoStageError(
                    f"token {token!r} is listed twice in the mapping: navsim's DataFrame.update fails "
                    "(cannot reindex on an axis with duplicate labels)"
                )
            comfort[token] = c
            if not math.isnan(w):  # DataFrame.update keeps the old (NaN) value where the new one is NaN
                weight[token] = w
    unlisted = [token for token in table if token not in comfort]
    if unlisted:
        raise TwoStageError(
            f"scored rows {unlisted[:5]} are in no group: navsim asserts no NaN two-frame comfort (AssertionError)"
        )
    final = {token: _final_score(row, comfort[token]) for token, row in table.items()}
    frame = {
        token: {**{c: _number(row.get(c)) for c in SUBSCORES}, "two_frame_extended_comfort": comfort[token]}
        | {"score": final[token]}
        for token, row in table.items()
    }
    order = list(table)
    group_results, stage_one, stage_two, combined = [], [], [], []
    for (now, prev), pairs in groups.items():
        firsts, seconds = {p[0] for p in pairs}, {p[1] for p in pairs}
        parts = {
            "stage_one_now": _weighted_mean(frame, weight, [t for t in order if t == now]),
            "stage_one_prev": _weighted_mean(frame, weight, [t for t in order if t == prev]),
            "stage_two_now_weighted": _weighted_mean(frame, weight, [t for t in order if t in firsts]),
            "stage_two_prev_weighted": _weighted_mean(frame, weight, [t for t in order if t in seconds]),
        }
        value = (
            parts["stage_one_now"] * parts["stage_two_now_weighted"]
            + parts["stage_one_prev"] * parts["stage_two_prev_weighted"]
        ) / 2
        one = [parts["stage_one_now"], parts["stage_one_prev"]]
        two = [parts["stage_two_now_weighted"], parts["stage_two_prev_weighted"]]
        stage_one += one
        stage_two += two
        combined.append(value)
        group_results.append(
            {
                "now": now,
                "prev": prev,
                "combined": _columns(_nanmean([value])),
                "stage_one": _columns(_nanmean(one)),
                "stage_two": _columns(_nanmean(two)),
                "components": {name: _columns(v) for name, v in parts.items()},
            }
        )
    return {
        "mapping_used": [[now, prev, [list(p) for p in pairs]] for (now, prev), pairs in groups.items()],
        "aggregator": {t: {"weight": weight.get(t, math.nan), "two_frame_extended_comfort": comfort[t]} for t in order},
        "final_scores": final,
        "groups": group_results,
        "overall": {
            "extended_pdm_score_stage_one": float(_nanmean(stage_one)[-1]),
            "extended_pdm_score_stage_two": float(_nanmean(stage_two)[-1]),
            "extended_pdm_score_combined": float(_nanmean(combined)[-1]),
        },
        "summary": {  # the means behind the CSV's summary rows, every column
            "stage_one": _columns(_nanmean(stage_one)),
            "stage_two": _columns(_nanmean(stage_two)),
            "combined": _columns(_nanmean(combined)),
        },
    }


def read_mapping(path: str | Path) -> list:
    """navsim's two-stage mapping from its split YAML (`reactive_all_mapping`) or a JSON list."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such mapping file") from None
    if path.suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ValueError(f"{path}: not readable YAML ({error})") from None
        if isinstance(data, dict):
            data = data.get("reactive_all_mapping")
    else:
        try:
            data = json.loads(text)
        except ValueError as error:
            raise ValueError(f"{path}: not a JSON file ({error})") from None
    if not isinstance(data, list) or not data:
        raise ValueError(
            f"{path}: expected a non-empty list [now, prev, [[now_i, prev_i], ...]] (reactive_all_mapping)"
        )
    return data


def _index(rows: Sequence[Mapping]) -> dict[str, Mapping]:
    table: dict[str, Mapping] = {}
    for i, row in enumerate(rows):
        token = row.get("token") if isinstance(row, Mapping) else None
        if not isinstance(token, str):
            raise TwoStageError(f"rows[{i}]: a score row needs its token (a string)")
        if token in table:
            raise TwoStageError(f"token {token!r} has two score rows: navsim's per-token lookups fail on it")
        table[token] = row
    return table


def _group(entry) -> tuple[str, str, list[tuple[str, str]]]:
    if not isinstance(entry, Sequence) or isinstance(entry, str) or len(entry) != 3:
        raise TwoStageError(f"mapping entry {entry!r}: expected [now, prev, [[now_i, prev_i], ...]]")
    now, prev, pairs = entry
    if not isinstance(pairs, Sequence) or isinstance(pairs, str):
        raise TwoStageError(f"mapping entry {now!r}: the follow-ups must be a list of [now, prev] pairs")
    out = []
    for pair in pairs:
        if isinstance(pair, str) or not isinstance(pair, Sequence) or len(pair) != 2:
            raise TwoStageError(f"group {now!r}: follow-up {pair!r} is not a [now, prev] pair (navsim unpacks two)")
        out.append((str(pair[0]), str(pair[1])))
    return str(now), str(prev), out


def _group_updates(table: Mapping, now: str, prev: str, pairs: list[tuple[str, str]]):
    """(token, two-frame comfort, weight) of one group, in `SceneAggregator.aggregate_scores`' order."""
    first = _pair_comfort(table, now, prev)
    updates = [(now, first, 1.0), (prev, first, 1.0)]
    for side, anchor in ((0, now), (1, prev)):
        tokens = [pair[side] for pair in pairs]
        missing = [t for t in tokens if t not in table]
        if missing:
            raise TwoStageError(f"group {now!r}: follow-ups {missing} have no score row: navsim's lookup fails")
        end = (_number(table[anchor].get("endpoint_x")), _number(table[anchor].get("endpoint_y")))
        starts = [(_number(table[t].get("start_point_x")), _number(table[t].get("start_point_y"))) for t in tokens]
        side_weights = dict(zip(tokens, follow_up_weights(end, starts), strict=True))
        if side == 0:
            now_weights = side_weights
        else:
            prev_weights = side_weights
    for a, b in pairs:
        c = _pair_comfort(table, a, b)
        updates += [(a, c, float(now_weights[a])), (b, c, float(prev_weights[b]))]
    return updates


def _pair_comfort(table: Mapping, now: str, prev: str) -> float:
    for token in (now, prev):
        if token not in table:
            raise TwoStageError(f"token {token!r} of a group has no score row: navsim raises Missing token in score_df")
    return two_frame_comfort(table[now], table[prev])


def _final_score(row: Mapping, comfort: float) -> float:
    """`compute_final_scores`: the row's own weighted metrics, EC put into its slot."""
    metrics = np.array(_numbers(row.get("weighted_metrics"), "weighted_metrics", row), dtype=np.float64)
    weights = np.array(_numbers(row.get("weighted_metrics_array"), "weighted_metrics_array", row), dtype=np.float64)
    if metrics.shape != (5,) or weights.shape != (5,):
        raise TwoStageError(f"token {row['token']!r}: weighted_metrics and their weights must hold 5 values each")
    metrics[EC_SLOT] = comfort
    total = weights.sum()
    if not total > 0:
        raise TwoStageError(f"token {row['token']!r}: weights sum to {total}: navsim asserts total_weight > 0")
    return float(_number(row.get("multiplicative_metrics_prod")) * ((metrics * weights).sum() / total))


def _weighted_mean(frame: Mapping, weight: Mapping, tokens: list[str]) -> np.ndarray:
    """`calculate_weighted_average_score` over the rows of `tokens` (row order): [columns]."""
    if not tokens:
        return np.full(len(SCORE_COLUMNS), np.nan)
    w = np.array([weight.get(t, math.nan) for t in tokens])
    scores = np.array([[frame[t][c] for c in SCORE_COLUMNS] for t in tokens])
    total = w.sum()
    if total == 0:
        return np.full(len(SCORE_COLUMNS), np.nan)
    return (scores * w[:, None]).sum(axis=0) / total


def _nanmean(values: list[np.ndarray]) -> np.ndarray:
    """pandas' column means: NaN skipped, NaN where a column holds nothing else."""
    stacked = np.array(values, dtype=np.float64).reshape(-1, len(SCORE_COLUMNS))
    counts = np.sum(~np.isnan(stacked), axis=0)
    sums = np.array([np.sum(column[~np.isnan(column)]) for column in stacked.T])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def _columns(values: np.ndarray) -> dict[str, float]:
    return {c: float(v) for c, v in zip(SCORE_COLUMNS, values, strict=True)}


def _states(row: Mapping) -> np.ndarray:
    states = np.array(_numbers(row.get("ego_simulated_states"), "ego_simulated_states", row), dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 11:
        raise TwoStageError(f"token {row.get('token')!r}: ego_simulated_states must be [T, 11], got {states.shape}")
    return states


def _numbers(value, name: str, row: Mapping):
    if value is None:
        raise TwoStageError(f"token {row.get('token')!r} has no {name} (an invalid row): navsim's run fails on it")
    return np.where(np.equal(np.array(value, dtype=object), None), np.nan, np.array(value, dtype=object))


def _number(value) -> float:
    return math.nan if value is None else float(value)
