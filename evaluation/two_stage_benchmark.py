"""Two-stage EPDMS of a benchmark run (`navplan benchmark --two-stage`), overall and per scenario tag.

The benchmark scores every token of the source on its own (v2 one-stage sub-scores, with the human
filter on original frames) and keeps what NAVSIM's `run_pdm_score` keeps of each: its time, the plan's
endpoint, the rear axle now and the simulated states. The rows of the tokens the mapping lists then go
through `scoring.two_stage.aggregate_two_stage`, as navsim v2.2 aggregates navhard; a tag's
figures are those of the groups whose first-stage frame carries the tag. Traffic replays its log in
both stages (navsim's two-stage script uses reactive agents there; navplan does not have them yet).

The mapping is the source's own (`synthetic-hard`), or navsim's split file (`--mapping`): the
`train_test_split/*_two_stage.yaml` of navsim's config (its `reactive_all_mapping`), or a JSON list of
`[now, prev, [[now_i, prev_i], ...]]`.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from navplan.scoring.two_stage import SUBSCORES, TwoStageError, aggregate_two_stage

_NAMES = dict(zip(("NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC"), SUBSCORES, strict=True))
WEIGHTS = [5.0, 5.0, 2.0, 2.0, 2.0]  # pdm_scorer.yaml: EP, TTC, LK, HC, EC


def score_rows(table: pa.Table) -> list[dict]:
    """The benchmark's rows in the layout `run_pdm_score` hands to the aggregation."""
    rows = []
    for r in table.to_pylist():
        row = {"token": r["token"], "valid": bool(r["valid"]) and r.get("states_v2") is not None}
        if not row["valid"]:
            rows.append(row)  # navsim's invalid row: no time, no states
            continue
        values = {name: r[f"{short}_v2"] for short, name in _NAMES.items()}
        row.update(
            log_name=r["log_name"],
            frame_type=0 if r["frame_type"] == "original" else 1,
            start_time=r["start_time"],
            endpoint_x=r["endpoint_x"],
            endpoint_y=r["endpoint_y"],
            start_point_x=r["start_point_x"],
            start_point_y=r["start_point_y"],
            ego_simulated_states=np.asarray(r["states_v2"]).reshape(-1, 11).tolist(),
            multiplicative_metrics_prod=values["no_at_fault_collisions"]
            * values["drivable_area_compliance"]
            * values["driving_direction_compliance"]
            * values["traffic_light_compliance"],
            weighted_metrics=[
                values["ego_progress"],
                values["time_to_collision_within_bound"],
                values["lane_keeping"],
                values["history_comfort"],
                0.0,
            ],
            weighted_metrics_array=WEIGHTS,
            **values,
        )
        rows.append(row)
    return rows


def two_stage_summary(table: pa.Table, mapping: list) -> dict:
    """{"all": ..., "by_tag": {tag: ...}}, each {"groups", "stage_one", "stage_two", "combined"} (EPDMS)
    with every column's stage means under "columns"."""
    if "states_v2" not in table.column_names:
        raise ValueError("the benchmark rows hold no simulated states: run it with two_stage=True (--two-stage)")
    rows = {row["token"]: row for row in score_rows(table)}
    tags = {r["token"]: [t for t in r["tags"].split(",") if t] for r in table.select(["token", "tags"]).to_pylist()}
    loaded = list(rows)
    groups = [entry for entry in mapping if entry[0] in rows or entry[1] in rows]
    if not groups:
        raise TwoStageError("no group of the mapping has a scored token")

    def aggregate(entries: list) -> dict:
        listed = {t for now, prev, pairs in entries for t in (now, prev, *[x for pair in pairs for x in pair])}
        result = aggregate_two_stage([rows[t] for t in rows if t in listed], entries, loaded)
        overall = result["overall"]
        return {
            "groups": len(result["groups"]),
            "stage_one": overall["extended_pdm_score_stage_one"],
            "stage_two": overall["extended_pdm_score_stage_two"],
            "combined": overall["extended_pdm_score_combined"],
            "columns": result["summary"],
        }

    by_tag = {}
    for tag in sorted({t for entry in groups for t in tags.get(entry[0], [])}):
        by_tag[tag] = aggregate([entry for entry in groups if tag in tags.get(entry[0], [])])
    return {"all": aggregate(groups), "by_tag": by_tag}


def markdown_two_stage(result: dict) -> str:
    lines = ["| set | groups | stage one | stage two | combined |", "|---|---|---|---|---|"]
    for label, row in [("all", result["all"]), *result["by_tag"].items()]:
        cells = " | ".join(
            "-" if not np.isfinite(row[k]) else f"{100 * row[k]:.1f}" for k in ("stage_one", "stage_two", "combined")
        )
        lines.append(f"| {label} | {row['groups']} | {cells} |")
    return "\n".join(lines)
