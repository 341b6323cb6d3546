"""EC of benchmark rows whose scenes do not name their previous frame (NAVSIM metric caches), with the
frames paired as NAVSIM's one-stage run pairs them (`run_pdm_score_one_stage.infer_start_adjacent_mapping`):
the original frames of each log sorted by time, each with the one before it when they start at most
0.55 s apart. A frame's EC compares the rollout of its plan with the rollout of the plan made at that
previous frame, as `SceneAggregator._compute_two_frame_comfort` does, and its EPDMS then weighs over 16.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa

from navplan.data.constants import EC_MAX_FRAME_GAP_S
from navplan.scoring.metric_table import aggregate, metric_names
from navplan.scoring.two_stage import TwoStageError, two_frame_comfort


def adjacent_frames(rows: list[dict]) -> dict[int, int]:
    """Row index of each frame -> row index of the frame before it in its log (NAVSIM's pairing)."""
    by_log: dict[str, list[int]] = {}
    for i, row in enumerate(rows):
        if row["valid"] and row.get("states_v2") is not None and row.get("frame_type") == "original":
            by_log.setdefault(row["log_name"], []).append(i)
    pairs = {}
    for indices in by_log.values():
        indices.sort(key=lambda i: rows[i]["start_time"])
        for before, now in zip(indices[:-1], indices[1:], strict=True):
            if abs(rows[now]["start_time"] - rows[before]["start_time"]) <= EC_MAX_FRAME_GAP_S:
                pairs[now] = before
    return pairs


def with_paired_ec(table: pa.Table) -> pa.Table:
    """The rows with EC (and so EPDMS) filled in where the scene left it undefined and its log holds
    the frame before it; everything else unchanged."""
    rows = table.to_pylist()
    names = metric_names("v2")
    for now, before in adjacent_frames(rows).items():
        row = rows[now]
        if not math.isnan(row["EC_v2"]):
            continue  # the scene named its previous frame and the benchmark planned on it
        try:
            ec = two_frame_comfort(_aggregation_row(row), _aggregation_row(rows[before]))
        except TwoStageError:
            continue  # frames that leave no common instants: EC stays undefined
        row["EC_v2"] = ec
        values = {name: np.array([row[f"{name}_v2"]]) for name in names}
        row["EPDMS_v2"] = float(aggregate(values, "v2")[0])
    return pa.Table.from_pylist(rows, schema=table.schema)


def _aggregation_row(row: dict) -> dict:
    states = np.asarray(row["states_v2"]).reshape(-1, 11)
    return {"token": row["token"], "start_time": row["start_time"], "ego_simulated_states": states}
