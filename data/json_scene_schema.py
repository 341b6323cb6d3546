"""The declared schema of `navsim_ref_scene/1` and `/2` files (msgspec, strict: no string is read as a
boolean or a number), with the plausible range of every value.

`decode_scene_file` turns parsed JSON into a `SceneFile` or raises `SchemaError` naming the value's path
(`agents[3].states[0].x`); `read_json_object` parses a file's text refusing duplicate keys, which
`json` would let the last one win. `json_schema()` is the JSON Schema published as
`docs/navsim_ref_scene.schema.json`, for other tools to validate against. What a schema cannot say
(keyframe grid, geometry, links between map objects) is checked by the parser and `Scene.validate`.
"""

from __future__ import annotations

import json
import math
import re
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta, Struct

from navplan.data.constants import CATEGORIES
from navplan.data.scene import (
    MAX_ACCELERATION_MPS2,
    MAX_AGENT_HEIGHT_M,
    MAX_AGENT_LENGTH_M,
    MAX_AGENT_WIDTH_M,
    MAX_COORDINATE_M,
    MAX_HEADING_RAD,
    MAX_SPEED_MPS,
)

FORMATS = ("navsim_ref_scene/1", "navsim_ref_scene/2")
MAX_HISTORY_S = 10.0

Coordinate = Annotated[float, Meta(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M, description="metres")]
Heading = Annotated[float, Meta(ge=-MAX_HEADING_RAD, le=MAX_HEADING_RAD, description="radians")]
Speed = Annotated[float, Meta(ge=-MAX_SPEED_MPS, le=MAX_SPEED_MPS, description="m/s")]
Acceleration = Annotated[float, Meta(ge=-MAX_ACCELERATION_MPS2, le=MAX_ACCELERATION_MPS2, description="m/s^2")]
Id = Annotated[str, Meta(min_length=1)] | int
Point = tuple[Coordinate, Coordinate]
Pose = tuple[Coordinate, Coordinate, Heading]
Ring = Annotated[list[Point], Meta(min_length=3, description="exterior ring [x, y], not closed")]
Polyline = Annotated[list[Point], Meta(min_length=2, description="[x, y] in driving direction")]


class EgoState(Struct):
    """The ego's rear axle in global metres; velocity and acceleration in its body frame."""

    x: Coordinate
    y: Coordinate
    heading: Heading
    vx: Speed
    vy: Speed = 0.0
    ax: Acceleration = 0.0
    ay: Acceleration = 0.0


class EgoHistoryState(EgoState, kw_only=True):
    t: Annotated[float, Meta(ge=-MAX_HISTORY_S, lt=0.0, description="seconds before now")]


class PreviousFrameEgo(EgoState):
    t: Annotated[float, Meta(ge=-MAX_HISTORY_S, lt=0.0)] = -0.5


class AgentState(Struct):
    t: Annotated[float, Meta(ge=-2.0, le=10.0, description="seconds from now, on the 0.5 s keyframe grid")]
    x: Coordinate
    y: Coordinate
    heading: Heading
    vx: Speed = 0.0
    vy: Speed = 0.0


class Agent(Struct):
    track_id: Id
    type: Literal[CATEGORIES]  # type: ignore[valid-type]
    length: Annotated[float, Meta(gt=0.0, le=MAX_AGENT_LENGTH_M)]
    width: Annotated[float, Meta(gt=0.0, le=MAX_AGENT_WIDTH_M)]
    states: Annotated[list[AgentState], Meta(min_length=1)]
    height: Annotated[float, Meta(ge=0.0, le=MAX_AGENT_HEIGHT_M)] | None = None


class Lane(Struct):
    id: Id
    roadblock_id: Id
    polygon: Ring
    centerline: Polyline
    speed_limit_mps: Annotated[float, Meta(ge=0.0, le=MAX_SPEED_MPS)] | None = None
    incoming: list[Id] = []
    outgoing: list[Id] = []
    connector: bool = False


class Roadblock(Struct):
    id: Id
    polygon: Ring
    lanes: list[Id] = []
    incoming: list[Id] = []
    outgoing: list[Id] = []
    connector: bool = False


class Area(Struct):
    id: Id
    polygon: Ring


class Map(Struct):
    lanes: list[Lane]
    roadblocks: list[Roadblock]
    intersections: list[Area] = []
    carpark_areas: list[Area] = []


class TrafficLight(Struct):
    lane_connector_id: Id
    red: bool = False


class CandidatePlan(Struct):
    name: str
    poses: Annotated[list[Pose], Meta(min_length=8, max_length=8, description="ego frame, 0.5 s apart")]
    previous_frame_poses: Annotated[list[Pose], Meta(min_length=8, max_length=8)] | None = None


class SceneFile(Struct):
    """One scene and its candidate plans. Keys outside the format are allowed and carried through."""

    format: Literal[FORMATS]  # type: ignore[valid-type]
    name: Annotated[str, Meta(min_length=1)]
    ego: EgoState
    map: Map
    route_roadblock_ids: list[Id]
    description: str = ""
    tags: list[str] = []
    timestamp_us: Annotated[int, Meta(ge=0, le=4_000_000_000_000_000)] = 10_000_000  # up to the year 2096
    log_name: str | None = None
    map_name: str | None = None
    ego_history: list[EgoHistoryState] = []
    previous_frame_ego: PreviousFrameEgo | None = None
    agents: list[Agent] = []
    traffic_lights: list[TrafficLight] = []
    human_trajectory: Annotated[list[Pose], Meta(min_length=8)] | None = None
    candidates: list[CandidatePlan] = []


class SchemaError(ValueError):
    """A value breaks the schema; the message names its path."""


def decode_scene_file(data: Any) -> SceneFile:
    """Parsed JSON as a `SceneFile`, strictly: `SchemaError` names the first value that breaks it."""
    try:
        return msgspec.convert(data, SceneFile, strict=True)
    except msgspec.ValidationError as error:
        raise SchemaError(_explained(str(error), data)) from None


def _explained(message: str, data: Any) -> str:
    """msgspec's `Expected `float` >= 0.0 - at `$.agents[3].length`` as
    `key 'agents[3].length': expected `float` >= 0.0, got -1.0`; a missing field under its own path."""
    text, _, where = message.partition(" - at `")
    parts = re.findall(r"\.([^.\[]+)|\[(\d+)\]", where.rstrip("`").removeprefix("$"))
    path = [key if key else int(index) for key, index in parts]
    missing = re.fullmatch(r"Object missing required field `(.+)`", text)
    if missing:
        return f"key {_dotted([*path, missing.group(1)])!r}: is missing"
    value = data
    try:
        for step in path:
            value = value[step]
    except (KeyError, IndexError, TypeError):
        value = None
    allowed = {"format": FORMATS, "type": CATEGORIES}.get(path[-1] if path else "")
    if text.startswith("Invalid enum value") and allowed:
        return f"key {_dotted(path)!r}: must be one of {allowed}, got {value!r}"
    text = f"key {_dotted(path)!r}: {text[:1].lower()}{text[1:]}"
    if "got" in text:  # msgspec named what it found (a type, an enum value)
        return text
    shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
    finite = not isinstance(value, float) or math.isfinite(value)
    return f"{text}, got {shown}" + ("" if finite else " (not a finite number)")


def _dotted(path: list) -> str:
    out = ""
    for step in path:
        out += f"[{step}]" if isinstance(step, int) else (f".{step}" if out else step)
    return out or "<root>"


def read_json_object(text: str) -> Any:
    """JSON text parsed with every object's keys checked to be unique (`ValueError` names the key)."""

    def unique(pairs: list[tuple[str, Any]]) -> dict:
        out = {}
        for key, value in pairs:
            if key in out:
                raise ValueError(f"key {key!r} appears twice in one object (the file is ambiguous)")
            out[key] = value
        return out

    return json.loads(text, object_pairs_hook=unique)


def json_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a scene file, as msgspec derives it from `SceneFile`."""
    schema = msgspec.json.schema(SceneFile)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "navsim_ref_scene", **schema}
