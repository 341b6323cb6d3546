"""The bad inputs tried so far, as a table: each is refused with a `ValueError` subclass (or, on the
command line, exit code 1 or 2 and a message) that names the file, key or argument; none prints a
traceback, none gives a silent wrong result."""

from __future__ import annotations

import copy
import json
import math
import os
import pickle
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from navplan.data.json_scene import JsonSceneError, load_json_scene
from navplan.sources.store import StoreError, load_store
from tests.conftest import REPO, VECTORS

BASE = VECTORS / "p05_straight_lead.json"  # a lead vehicle, lanes, roadblocks, candidates with previous plans


def _set(path: str, value):
    """A mutation that sets `path` ("agents.0.states.1.t") in the scene's JSON."""

    def mutate(data):
        *parents, last = path.split(".")
        node = data
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return mutate


def _delete(path: str):
    def mutate(data):
        *parents, last = path.split(".")
        node = data
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        del node[int(last) if isinstance(node, list) else last]

    return mutate


def _states_out_of_order(data):
    states = data["agents"][0]["states"]
    states[0], states[1] = states[1], states[0]


SCENE_FILES = [  # (id, mutation, what the message names)
    ("agent state without x", _delete("agents.0.states.0.x"), "agents[0].states[0].x': is missing"),
    ("agent state with t = -1", _set("agents.0.states.0.t", -1), "agents[0].states[0].t': must lie in [0, 10.0] s"),
    (
        "agent state with t = 1e9",
        _set("agents.0.states.0.t", 1e9),
        "key 'agents[0].states[0].t': expected `float` <= 10.0",
    ),
    ("agent state off the keyframe grid", _set("agents.0.states.1.t", 0.25), "must lie on the 0.5 s keyframe grid"),
    ("agent states out of order", _states_out_of_order, "agents[0].states[1].t': must increase"),
    (
        "agent state x NaN",
        _set("agents.0.states.0.x", float("nan")),
        "key 'agents[0].states[0].x': expected `float` >= -10000000.0",
    ),
    (
        "agent state heading a string",
        _set("agents.0.states.0.heading", "north"),
        "key 'agents[0].states[0].heading': expected `float`",
    ),
    ("agent with no states", _set("agents.0.states", []), "key 'agents[0].states': expected `array` of length >= 1"),
    (
        "agent of an unknown type",
        _set("agents.0.type", "spaceship"),
        "key 'agents[0].type': must be one of ('vehicle', 'pedestrian', 'bicycle', 'traffic_cone'",
    ),
    ("agent of negative length", _set("agents.0.length", -4.0), "key 'agents[0].length': expected `float` > 0.0"),
    ("agent width infinite", _set("agents.0.width", float("inf")), "key 'agents[0].width': expected `float` <= 10.0"),
    ("agents not a list", _set("agents", {"a": 1}), "key 'agents': expected `array`, got `object`"),
    ("agent states a number", _set("agents.0.states", 5), "key 'agents[0].states': expected `array`, got `int`"),
    (
        "lane successors a number",
        _set("map.lanes.0.outgoing", 7),
        "key 'map.lanes[0].outgoing': expected `array`, got `int`",
    ),
    (
        "candidate of 5 poses",
        _set("candidates.0.poses", [[1.0, 0.0, 0.0]] * 5),
        "key 'candidates[0].poses': expected `array` of length >= 8",
    ),
    (
        "previous plan of 9 poses",
        _set("candidates.0.previous_frame_poses", [[1.0, 0.0, 0.0]] * 9),
        "key 'candidates[0].previous_frame_poses': expected `array` of length <= 8",
    ),
    (
        "candidate pose NaN",
        _set("candidates.0.poses.3", [float("nan"), 0.0, 0.0]),
        "key 'candidates[0].poses[3][0]': expected `float` >= -10000000.0",
    ),
    (
        "candidate pose a string",
        _set("candidates.0.poses.3", "ahead"),
        "key 'candidates[0].poses[3]': expected `array`, got `str`",
    ),
    ("candidate without a name", _delete("candidates.0.name"), "candidates[0].name': is missing"),
    (
        "human trajectory of 3 poses",
        _set("human_trajectory", [[1.0, 0.0, 0.0]] * 3),
        "key 'human_trajectory': expected `array` of length >= 8",
    ),
    (
        "roadblock polygon NaN",
        _set("map.roadblocks.0.polygon.1", [float("nan"), 0.0]),
        "key 'map.roadblocks[0].polygon[1][0]': expected `float` >= -10000000.0",
    ),
    (
        "roadblock polygon of 2 points",
        _set("map.roadblocks.0.polygon", [[0.0, 0.0], [1.0, 1.0]]),
        "key 'map.roadblocks[0].polygon': expected `array` of length >= 3",
    ),
    (
        "lane polygon inf",
        _set("map.lanes.0.polygon.0", [float("inf"), 0.0]),
        "key 'map.lanes[0].polygon[0][0]': expected `float` <= 10000000.0",
    ),
    (
        "lane centreline of one point",
        _set("map.lanes.0.centerline", [[0.0, 0.0]]),
        "key 'map.lanes[0].centerline': expected `array` of length >= 2",
    ),
    (
        "lane speed limit inf",
        _set("map.lanes.0.speed_limit_mps", float("inf")),
        "key 'map.lanes[0].speed_limit_mps': expected `float` <= 100.0",
    ),
    (
        "lane speed limit negative",
        _set("map.lanes.0.speed_limit_mps", -5.0),
        "key 'map.lanes[0].speed_limit_mps': expected `float` >= 0.0",
    ),
    (
        "lane speed limit a string",
        _set("map.lanes.0.speed_limit_mps", "fast"),
        "key 'map.lanes[0].speed_limit_mps': expected `float",
    ),
    ("map missing", _delete("map"), "key 'map': is missing"),
    ("ego missing", _delete("ego"), "key 'ego': is missing"),
    ("ego speed NaN", _set("ego.vx", float("nan")), "key 'ego.vx': expected `float` >= -100.0"),
    ("ego history out of order", _set("ego_history.0.t", -0.2), "Scene.ego_times: must be strictly increasing"),
    (
        "route through an unknown roadblock",
        _set("route_roadblock_ids", ["no-such-block"]),
        "Scene.route_roadblock_ids: names unknown roadblock",
    ),
    ("another format", _set("format", "navsim_ref_scene/9"), "key 'format': must be one of"),
    (
        "root not an object",
        lambda data: data.clear() or data.update({"format": "navsim_ref_scene/1"}),
        "key 'name': is missing",
    ),
]


def _insert(path: str, index: int, value_of):
    """A mutation that inserts `value_of(list)` at `index` of the list at `path`."""

    def mutate(data):
        node = data
        for key in path.split("."):
            node = node[int(key)] if isinstance(node, list) else node[key]
        node.insert(index, value_of(node))

    return mutate


NAN = float("nan")
SCENE_FILES += [  # the schema: strict types (no string read as a boolean or number) and plausible ranges
    (
        "light red as a string",
        _set("traffic_lights", [{"lane_connector_id": "R1_0", "red": "false"}]),
        "key 'traffic_lights[0].red': expected `bool`, got `str`",
    ),
    (
        "lane connector flag a string",
        _set("map.lanes.0.connector", "no"),
        "key 'map.lanes[0].connector': expected `bool`, got `str`",
    ),
    (
        "roadblock connector flag a number",
        _set("map.roadblocks.0.connector", 1),
        "key 'map.roadblocks[0].connector': expected `bool`, got `int`",
    ),
    ("tags a string", _set("tags", "highway"), "key 'tags': expected `array`, got `str`"),
    ("a tag a number", _set("tags", ["lead", 3]), "key 'tags[1]': expected `str`, got `int`"),
    ("ego x a numeric string", _set("ego.x", "12.5"), "key 'ego.x': expected `float`, got `str`"),
    ("ego vy a boolean", _set("ego.vy", True), "key 'ego.vy': expected `float`, got `bool`"),
    ("timestamp a float", _set("timestamp_us", 1.5e7), "key 'timestamp_us': expected `int`, got `float`"),
    ("timestamp negative", _set("timestamp_us", -1), "key 'timestamp_us': expected `int` >= 0"),
    ("name empty", _set("name", ""), "key 'name': expected `str` of length >= 1"),
    ("format missing", _delete("format"), "key 'format': is missing"),
    ("ego x beyond 1e7 m", _set("ego.x", 2e7), "key 'ego.x': expected `float` <= 10000000.0, got 20000000.0"),
    ("ego speed 200 m/s", _set("ego.vx", 200.0), "key 'ego.vx': expected `float` <= 100.0, got 200.0"),
    ("ego acceleration 80 m/s2", _set("ego.ax", 80.0), "key 'ego.ax': expected `float` <= 50.0"),
    ("ego history after now", _set("ego_history.0.t", 0.5), "key 'ego_history[0].t': expected `float` <"),
    ("ego history without its time", _delete("ego_history.0.t"), "key 'ego_history[0].t': is missing"),
    (
        "timestamp in the year 3000",
        _set("timestamp_us", 32_503_680_000_000_000),
        "key 'timestamp_us': expected `int` <=",
    ),
    (
        "previous ego speed a string",
        _set("previous_frame_ego.vx", "3"),
        "key 'previous_frame_ego.vx': expected `float`, got `str`",
    ),
    (
        "agent speed 150 m/s",
        _set("agents.0.states.0.vx", 150.0),
        "key 'agents[0].states[0].vx': expected `float` <= 100.0",
    ),
    ("agent 80 m long", _set("agents.0.length", 80.0), "key 'agents[0].length': expected `float` <= 50.0"),
    ("agent height negative", _set("agents.0.height", -1.0), "key 'agents[0].height': expected `float` >= 0.0"),
    (
        "agent heading 100 rad",
        _set("agents.0.states.0.heading", 100.0),
        "key 'agents[0].states[0].heading': expected `float` <= 12.56",
    ),
    (
        "agent track id a boolean",
        _set("agents.0.track_id", True),
        "key 'agents[0].track_id': expected `int | str`, got `bool`",
    ),
    (
        "agent track id null",
        _set("agents.0.track_id", None),
        "key 'agents[0].track_id': expected `int | str`, got `null`",
    ),
    ("agent type a number", _set("agents.0.type", 0), "key 'agents[0].type': expected `str`, got `int`"),
    (
        "candidate pose of two numbers",
        _set("candidates.0.poses.0", [1.0, 0.0]),
        "key 'candidates[0].poses[0]': expected `array` of length 3",
    ),
    ("candidate name a number", _set("candidates.0.name", 5), "key 'candidates[0].name': expected `str`, got `int`"),
    ("human pose NaN", _set("human_trajectory.2", [NAN, 0.0, 0.0]), "key 'human_trajectory[2][0]'"),
    (
        "speed limit 500 m/s",
        _set("map.lanes.0.speed_limit_mps", 500.0),
        "key 'map.lanes[0].speed_limit_mps': expected `float` <= 100.0",
    ),
    ("route ids a string", _set("route_roadblock_ids", "R0"), "key 'route_roadblock_ids': expected `array`, got `str`"),
    (
        "intersection of two points",
        _set("map.intersections", [{"id": "I", "polygon": [[0.0, 0.0], [1.0, 1.0]]}]),
        "key 'map.intersections[0].polygon': expected `array` of length >= 3",
    ),
    ("lane id empty", _set("map.lanes.0.id", ""), "key 'map.lanes[0].id'"),
]
SCENE_FILES += [  # geometry and links, which no type can say (Scene.validate: every source)
    (
        "centreline of three identical points",
        _set("map.lanes.0.centerline", [[0.0, 0.0]] * 3),
        "Scene.map.lanes[R0_0].centerline: repeats a point",
    ),
    (
        "centreline with a repeated point",
        _insert("map.lanes.0.centerline", 5, lambda line: line[5]),
        "Scene.map.lanes[R0_0].centerline: repeats a point",
    ),
    (
        "roadblock polygon of no area",
        _set("map.roadblocks.0.polygon", [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
        "Scene.map.roadblocks[R0].polygon: has no area",
    ),
    (
        "lane polygon of no area",
        _set("map.lanes.0.polygon", [[5.0, 5.0]] * 4),
        "Scene.map.lanes[R0_0].polygon: has no area",
    ),
    (
        "carpark of no area",
        _set("map.carpark_areas", [{"id": "P", "polygon": [[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]]}]),
        "Scene.map.carpark_areas[P].polygon: has no area",
    ),
    ("two lanes of one id", _set("map.lanes.1.id", "R0_0"), "Scene.map.lanes: lane ids must be unique, 'R0_0' repeats"),
    (
        "two roadblocks of one id",
        _set("map.roadblocks.1.id", "R0"),
        "Scene.map.roadblocks: roadblock ids must be unique, 'R0' repeats",
    ),
    (
        "lane leading to a missing lane",
        _set("map.lanes.0.outgoing", ["nowhere"]),
        "Scene.map.lanes[R0_0]: links lane 'nowhere'",
    ),
    (
        "lane coming from a missing lane",
        _set("map.lanes.3.incoming", ["R0_0", "ghost"]),
        "Scene.map.lanes[R1_0]: links lane 'ghost'",
    ),
    (
        "lane of a missing roadblock",
        _set("map.lanes.0.roadblock_id", "nowhere"),
        "Scene.map.lanes[R0_0]: names unknown roadblock 'nowhere'",
    ),
    (
        "roadblock holding a missing lane",
        _set("map.roadblocks.0.lanes", ["R0_0", "ghost"]),
        "Scene.map.roadblocks[R0]: holds lane 'ghost'",
    ),
    (
        "roadblock leading nowhere",
        _set("map.roadblocks.0.outgoing", ["ghost"]),
        "Scene.map.roadblocks[R0]: links roadblock 'ghost'",
    ),
]


@pytest.fixture(scope="module")
def base_scene() -> dict:
    return json.loads(BASE.read_text())


@pytest.mark.parametrize("case", SCENE_FILES, ids=[c[0] for c in SCENE_FILES])
def test_a_bad_scene_file_is_refused_naming_the_file_and_key(case, base_scene, tmp_path):
    name, mutate, message = case
    data = copy.deepcopy(base_scene)
    mutate(data)
    path = tmp_path / "bad_scene.json"
    path.write_text(json.dumps(data))  # NaN and inf as JSON writes them (NaN, Infinity), as a careless writer would
    with pytest.raises(JsonSceneError) as raised:
        load_json_scene(path)
    assert str(path) in str(raised.value) and message in str(raised.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "not valid JSON"),
        ('{"format": ', "not valid JSON"),
        ("[1, 2]", "key '<root>': must be an object"),
        ("[" * 100_000 + "]" * 100_000, "nests deeper than a scene file can"),
    ],
    ids=["empty file", "truncated file", "a list", "nested 100,000 deep"],
)
def test_an_unreadable_scene_file_is_refused_by_name(text, message, tmp_path):
    path = tmp_path / "broken.json"
    path.write_text(text)
    with pytest.raises(JsonSceneError, match=message):
        load_json_scene(path)


def test_a_key_given_twice_is_refused_not_last_one_wins(base_scene, tmp_path):
    text = json.dumps(base_scene).replace(
        '"traffic_lights": []', '"traffic_lights": [{"lane_connector_id": "R1_0", "red": true, "red": false}]'
    )
    path = tmp_path / "twice.json"
    path.write_text(text)
    with pytest.raises(JsonSceneError, match=r"twice\.json: key 'red' appears twice in one object"):
        load_json_scene(path)


@pytest.mark.parametrize(
    "content", [b"\xff\xfe{}", '{"name": "caf\u00e9"}'.encode("latin-1")], ids=["utf-16 mark", "latin-1"]
)
def test_a_file_that_is_not_utf8_is_named(content, tmp_path):
    path = tmp_path / "latin.json"
    path.write_bytes(content)
    with pytest.raises(JsonSceneError, match=r"latin\.json: not UTF-8 text"):
        load_json_scene(path)


def _shifted(data: dict, dx: float, dy: float) -> None:
    """Every global coordinate of a scene moved by (dx, dy): the ego, its history, agents, the map."""
    for state in [data["ego"], *data["ego_history"], data["previous_frame_ego"]]:
        state["x"] += dx
        state["y"] += dy
    for agent in data["agents"]:
        for state in agent["states"]:
            state["x"] += dx
            state["y"] += dy
    m = data["map"]
    for item in m["lanes"] + m["roadblocks"] + m.get("intersections", []) + m.get("carpark_areas", []):
        item["polygon"] = [[x + dx, y + dy] for x, y in item["polygon"]]
    for lane in m["lanes"]:
        lane["centerline"] = [[x + dx, y + dy] for x, y in lane["centerline"]]


PLAUSIBLE = [  # unusual but real: accepted and scored
    ("an 18 m articulated bus", lambda d: d["agents"][0].update(length=18.0, width=2.55, height=3.4)),
    ("a 40 m/s highway", lambda d: (d["ego"].update(vx=40.0), d["agents"][0]["states"][0].update(vx=40.0))),
    ("UTM coordinates of 4e6 m", lambda d: _shifted(d, 500_000.0, 4_000_000.0)),
]


@pytest.mark.parametrize("case", PLAUSIBLE, ids=[c[0] for c in PLAUSIBLE])
def test_a_plausible_unusual_scene_is_still_accepted_and_scored(case, base_scene, tmp_path):
    from navplan.scoring.scorer import score

    data = copy.deepcopy(base_scene)
    case[1](data)
    path = tmp_path / "unusual.json"
    path.write_text(json.dumps(data))
    item = load_json_scene(path)
    result = score(item.scene, np.stack([c.poses for c in item.candidates]), "v1")
    assert np.all(np.isfinite(result.PDMS))


def test_the_published_json_schema_is_the_one_the_reader_enforces(base_scene):
    """docs/navsim_ref_scene.schema.json is what `json_schema()` derives from the reader's types."""
    from navplan.data.json_scene_schema import json_schema

    published = json.loads((REPO / "docs" / "navsim_ref_scene.schema.json").read_text())
    assert published == json.loads(json.dumps(json_schema()))
    scene = published["$defs"]["SceneFile"]
    assert set(scene["required"]) == {"format", "name", "ego", "map", "route_roadblock_ids"}
    assert published["$defs"]["TrafficLight"]["properties"]["red"]["type"] == "boolean"


def test_a_lane_with_speed_limit_zero_is_scored(base_scene, tmp_path):
    """Once a crash: PDM-Closed's zero-speed proposals took shapely.ops, which was not imported."""
    from navplan.scoring.scorer import score

    data = copy.deepcopy(base_scene)
    for lane in data["map"]["lanes"]:
        lane["speed_limit_mps"] = 0.0
    path = tmp_path / "zero.json"
    path.write_text(json.dumps(data))
    item = load_json_scene(path)
    result = score(item.scene, np.stack([c.poses for c in item.candidates]), "v1")
    assert np.all(np.isfinite(result.PDMS))


def test_navplan_evaluate_of_a_scene_with_speed_limit_zero_scores_it(base_scene, tmp_path):
    """Once it reported "scenes": 0, "invalid": 1 with exit code 0 and no reason."""
    data = copy.deepcopy(base_scene)
    for lane in data["map"]["lanes"]:
        lane["speed_limit_mps"] = 0.0
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "zero.json").write_text(json.dumps({**data, "name": "zero"}))
    run = _cli("evaluate", "--scenes", str(tmp_path / "scenes"), "--policy", "constant_velocity", "--json")
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert (result["scenes"], result["invalid"]) == (1, 0) and 0 <= result["PDMS"] <= 1


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "navplan.evaluation.cli", *args], capture_output=True, text=True, cwd=cwd
    )


def test_navplan_score_reports_a_bad_file_and_scores_the_rest(base_scene, tmp_path):
    bad = tmp_path / "bad.json"
    data = copy.deepcopy(base_scene)
    del data["agents"][0]["states"][0]["x"]
    bad.write_text(json.dumps(data))
    run = _cli("score", str(bad), str(BASE), "--json")
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert f"{bad}: key 'agents[0].states[0].x': is missing" in run.stderr
    assert json.loads(run.stdout.strip())["scene"] == "p05_straight_lead"  # the good file after it was still scored


STORE_CASES = [  # (id, how the file is made, what the message names)
    ("zero-byte store", lambda path: path.write_bytes(b""), "empty file"),
    (
        "truncated store",
        lambda path: path.write_bytes(b"PK\x03\x04 not a zip at all"),
        "not a readable .npz scene store",
    ),
    ("a folder named .npz", lambda path: path.mkdir(), "a folder"),
    ("an npz without a manifest", lambda path: np.savez(path, x=np.zeros(3)), "manifest missing or unreadable"),
    (
        "a store of another format version",
        lambda path: np.savez(path, manifest=np.frombuffer(b'{"format": "navplan_store/1"}', np.uint8)),
        "format 'navplan_store/1', this version reads 'navplan_store/2' and 'navplan_store/3'",
    ),
]


@pytest.mark.parametrize("case", STORE_CASES, ids=[c[0] for c in STORE_CASES])
def test_a_bad_store_is_refused_naming_the_file(case, tmp_path):
    name, make, message = case
    path = tmp_path / "scenes.npz"
    make(path)
    with pytest.raises(StoreError) as raised:
        load_store(path)
    assert str(path) in str(raised.value) and message in str(raised.value)


def _store_edited(tmp_path: Path, edit) -> Path:
    """A store of three synthetic scenes whose manifest `edit(manifest, arrays)` changed, every checksum
    recomputed after: what an edit by hand, or a buggy writer, leaves that checksums cannot catch."""
    import hashlib

    from navplan.data.synthetic import generate_scene
    from navplan.sources.store import write_npz, write_store

    path = write_store([generate_scene("synthetic-mini", i) for i in range(3)], tmp_path / "good.npz")
    with np.load(path) as archive:
        manifest = json.loads(archive["manifest"].tobytes().decode())
        arrays = {name: archive[name] for name in manifest["sha256"]}
    edit(manifest, arrays)
    manifest["sha256"] = {
        name: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest() for name, a in arrays.items()
    }
    text = json.dumps(manifest).encode()
    members = {
        "manifest": np.frombuffer(text, np.uint8),
        "manifest_sha256": np.frombuffer(hashlib.sha256(text).hexdigest().encode(), np.uint8),
        **arrays,
    }
    write_npz(tmp_path / "edited.npz", members)
    return tmp_path / "edited.npz"


def _shape_of(scene: int, name: str, shape):
    def edit(manifest, arrays):
        manifest["scenes"][scene]["shapes"][name] = shape

    return edit


def _drop_tail(member: str, count: int):
    def edit(manifest, arrays):
        arrays[member] = arrays[member][:-count]

    return edit


def _add_tail(member: str):
    def edit(manifest, arrays):
        arrays[member] = np.concatenate([arrays[member], arrays[member][:3]])

    return edit


def _nested(manifest, arrays):
    deep: dict = {}
    node = deep
    for _ in range(40):
        node["x"] = {}
        node = node["x"]
    manifest["scenes"][0]["deep"] = deep


EDITED_STORES = [  # (id, edit, what the message names); each passes every checksum
    ("a record one row short", _shape_of(0, "human_future", [9, 3]), "its scene records"),
    ("a negative shape", _shape_of(1, "human_future", [-10, 3]), "is not a list of non-negative integers"),
    ("a shape of text", _shape_of(0, "ego_states", ["4", 7]), "is not a list of non-negative integers"),
    ("a member with values left over", _add_tail("ego_states"), "member 'ego_states' holds"),
    ("a member cut short", _drop_tail("agent_poses", 3), "member 'agent_poses' holds"),
    (
        "a record reading a member the store lacks",
        _shape_of(0, "no_such_member", [4]),
        "reads member 'no_such_member', which the store lacks",
    ),
    ("scenes not a list", lambda m, a: m.update(scenes={"0": m["scenes"][0]}), "the manifest's scenes must be a list"),
    ("a manifest nested 40 deep", _nested, "nests deeper than a store's"),
]


@pytest.mark.parametrize("case", EDITED_STORES, ids=[c[0] for c in EDITED_STORES])
def test_a_store_that_cannot_decode_what_was_written_is_refused_before_any_scene(case, tmp_path):
    name, edit, message = case
    path = _store_edited(tmp_path, edit)
    with pytest.raises(StoreError) as raised:
        from navplan.sources.store import StoreReader

        StoreReader(path)  # refused on opening, before a scene is decoded
    assert str(path) in str(raised.value) and message in str(raised.value), str(raised.value)


def test_an_edited_store_that_still_fits_is_read_exactly(tmp_path):
    """The control: re-checksumming alone changes nothing."""
    from navplan.data.synthetic import generate_scene
    from navplan.sources.store import scenes_equal

    path = _store_edited(tmp_path, lambda manifest, arrays: None)
    assert scenes_equal(load_store(path), [generate_scene("synthetic-mini", i) for i in range(3)])


ENV_CONFIGS = [  # (id, config, what the message names)
    ("observation as a string", {"observation": "bev"}, "config observation must be a dict of"),
    ("empty scenes", {"scenes": ""}, "config scenes is empty"),
    ("human_filter 'no'", {"human_filter": "no"}, "config human_filter must be True or False, got 'no'"),
    ("negative scene_limit", {"scene_limit": -3}, "config scene_limit must be a positive integer"),
    ("unknown key", {"reward": "pdms"}, "unknown config key(s) ['reward']"),
    ("version v3", {"version": "v3"}, "config version must be 'v1', 'v2' or 'v2-two-stage', got 'v3'"),
    ("bev 'yes'", {"observation": {"bev": "yes"}}, "observation.bev must be True or False"),
    ("unknown observation key", {"observation": {"lidar": True}}, "unknown config observation key(s) ['lidar']"),
    ("zero agents", {"observation": {"max_agents": 0}}, "observation.max_agents must be a positive integer"),
    (
        "NaN radius",
        {"observation": {"agent_radius_m": math.nan}},
        "observation.agent_radius_m must be a positive number",
    ),
]


@pytest.mark.parametrize("case", ENV_CONFIGS, ids=[c[0] for c in ENV_CONFIGS])
def test_a_bad_env_config_is_refused_naming_the_key(case):
    import gymnasium as gym

    import navplan.envs  # noqa: F401

    name, config, message = case
    with pytest.raises(ValueError) as raised:
        gym.make("NavsimPlan-v0", config=config)
    assert message in str(raised.value)


VECTOR_ENV_CALLS = [  # (id, gym.make_vec keyword arguments, error type, what the message names)
    ("a typo for group_size", {"num_envs": 4, "grop_size": 4}, TypeError, "grop_size"),
    ("num_envs True", {"num_envs": True}, ValueError, "num_envs must be a positive integer, got True"),
    ("num_envs 0", {"num_envs": 0}, ValueError, "num_envs must be a positive integer, got 0"),
    ("group size not dividing", {"num_envs": 4, "group_size": 3}, ValueError, "group_size"),
    ("max_episode_steps 0", {"num_envs": 2, "max_episode_steps": 0}, ValueError, "max_episode_steps must be None"),
]


@pytest.mark.parametrize("case", VECTOR_ENV_CALLS, ids=[c[0] for c in VECTOR_ENV_CALLS])
@pytest.mark.parametrize("env_id", ["NavsimPlan-v0", "HighwayPlan-v0"])
def test_a_bad_vector_env_argument_is_refused_by_name(case, env_id):
    import gymnasium as gym

    import navplan.envs  # noqa: F401

    name, kwargs, error, message = case
    config = {"scenes": "synthetic-mini", "scene_limit": 8} if env_id == "NavsimPlan-v0" else {"scene_limit": 8}
    with pytest.raises(error, match=re.escape(message)):
        gym.make_vec(env_id, vectorization_mode="vector_entry_point", config=config, **kwargs)


RESET_OPTIONS = [  # (id, vector env?, options, what the message names)
    ("options a string", False, "group_size", "reset options must be a dict (or None), got str 'group_size'"),
    ("options a list", True, ["scene_tokens"], "reset options must be a dict (or None), got list"),
    ("scene_tokens None", True, {"scene_tokens": None}, "scene_tokens must be a list of tokens, got None"),
    ("scene_tokens a string", True, {"scene_tokens": "abc"}, "scene_tokens must be a list of tokens, got 'abc'"),
    ("scene_tokens of numbers", True, {"scene_tokens": [1, 2]}, "scene_tokens must hold scene tokens (strings)"),
    ("scene_token a number", False, {"scene_token": 3}, "scene_token must be a scene token (a string), got 3"),
    ("scene_index True", False, {"scene_index": True}, "scene_index must be an integer in [0, 4), got True"),
    ("scene_index 1.0", False, {"scene_index": 1.0}, "scene_index must be an integer in [0, 4), got 1.0"),
    ("an unknown option", False, {"seed": 3}, "unknown reset option(s) ['seed']"),
    ("group_size True", True, {"group_size": True}, "group_size must be a positive divisor of num_envs=2, got True"),
]


@pytest.mark.parametrize("case", RESET_OPTIONS, ids=[c[0] for c in RESET_OPTIONS])
def test_a_bad_reset_option_is_refused_by_name(case):
    import gymnasium as gym

    import navplan.envs  # noqa: F401

    name, vector, options, message = case
    config = {"scenes": "synthetic-mini", "scene_limit": 4}
    if vector:
        env = gym.make_vec("NavsimPlan-v0", num_envs=2, vectorization_mode="vector_entry_point", config=config)
    else:
        env = gym.make("NavsimPlan-v0", config=config).unwrapped
    with pytest.raises(ValueError, match=re.escape(message)):
        env.reset(seed=0, options=options)


ACTIONS = [  # (id, action, what the message names)
    ("numeric strings", np.full((8, 3), "1.5"), "action: expected real numbers, got strings"),
    ("a string", "forward", "action: expected numbers, got a str 'forward'"),
    ("complex numbers", np.ones((8, 3)) * (1 + 2j), "action: expected real numbers, got complex numbers"),
    ("an object array", np.array([[1.0, 0.0, 0.0]] * 8, dtype=object), "action: expected real numbers, got objects"),
    ("booleans", np.ones((8, 3), bool), "action: expected real numbers, got booleans"),
    ("ragged lists", [[1.0, 0.0, 0.0]] * 7 + [[1.0]], "action: expected an array of numbers"),
    ("seven poses", np.zeros((7, 3)), "action must have shape (8, 3)"),
]


@pytest.mark.parametrize("case", ACTIONS, ids=[c[0] for c in ACTIONS])
def test_a_bad_action_is_refused_by_name(case):
    import gymnasium as gym

    import navplan.envs  # noqa: F401

    name, action, message = case
    env = gym.make("NavsimPlan-v0", config={"scenes": "synthetic-mini", "scene_limit": 2}).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(message)):
        env.step(action)


PLANS = [  # (id, plans, what the message names): score()'s own refusals
    ("seven poses", np.zeros((2, 7, 3)), "plans: expected shape [K, 8, 3] (x, y, heading per pose), got (2, 7, 3)"),
    ("two columns", np.zeros((2, 8, 2)), "plans: expected shape [K, 8, 3]"),
    ("numeric strings", np.full((1, 8, 3), "0"), "plans: expected real numbers, got strings"),
    ("complex", np.zeros((1, 8, 3), complex), "plans: expected real numbers, got complex numbers"),
    ("NaN", np.full((1, 8, 3), np.nan), "plans: non-finite value (NaN or inf) at index (0, 0, 0)"),
]


@pytest.mark.parametrize("case", PLANS, ids=[c[0] for c in PLANS])
def test_score_refuses_plans_that_are_not_k_by_8_by_3_real_numbers(case):
    from navplan.data.synthetic import generate_scene
    from navplan.scoring.scorer import score

    name, plans, message = case
    with pytest.raises(ValueError, match=re.escape(message)):
        score(generate_scene("synthetic-mini", 0), plans, "v1")


def test_a_missing_scene_path_is_named():
    import gymnasium as gym

    import navplan.envs  # noqa: F401

    with pytest.raises(FileNotFoundError, match="'/no/such/scenes': no such file or folder"):
        gym.make("NavsimPlan-v0", config={"scenes": "/no/such/scenes"})


EVALUATE_CALLS = [  # (id, keyword arguments over a good call, what the message names)
    ("unknown policy", {"policy": "nosuch"}, "unknown policy 'nosuch'"),
    ("unimportable policy spec", {"policy": "no_such_module:Planner"}, "cannot import module 'no_such_module'"),
    (
        "kwargs for a built policy",
        {"policy": "constant_velocity", "policy_kwargs": {"speed": 1}},
        "could not be built with kwargs",
    ),
    ("negative limit", {"limit": -3}, "limit must be a positive integer or None, got -3"),
    ("batch size 0", {"batch_size": 0}, "batch_size must be a positive integer, got 0"),
    ("zero workers", {"workers": 0}, "workers must be a positive integer, got 0"),
    ("unknown scene source", {"scenes": "scenes.txt"}, "unknown scene source 'scenes.txt'"),
    ("missing scene folder", {"scenes": "/no/such/folder"}, "no such file or folder"),
]


@pytest.mark.parametrize("case", EVALUATE_CALLS, ids=[c[0] for c in EVALUATE_CALLS])
def test_a_bad_evaluate_call_is_refused_naming_the_argument(case, tmp_path, monkeypatch):
    from navplan.evaluation.benchmark import evaluate

    name, overrides, message = case
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scenes.txt").write_text("not scenes")
    arguments = {
        "policy": "constant_velocity",
        "scenes": "synthetic-mini",
        "out": tmp_path / "x.parquet",
        "limit": 2,
        "progress": False,
        **overrides,
    }
    # a missing path too (SceneSourceNotFound is a ValueError and a FileNotFoundError)
    with pytest.raises(ValueError) as raised:
        evaluate(**arguments)
    assert message in str(raised.value) and not (tmp_path / "x.parquet").exists()


def _store(tmp_path: Path) -> Path:
    from navplan.evaluation.build_store import build_store

    return build_store("synthetic-mini", tmp_path / "mini.npz", limit=2, workers=1, progress=False)


CLI_CASES = [  # (id, arguments, exit code, what stderr names)
    (
        "benchmark --limit -3",
        ["benchmark", "--policy", "human", "--limit", "-3"],
        2,
        "argument --limit: expected a positive integer, got '-3'",
    ),
    (
        "benchmark --batch-size abc",
        ["benchmark", "--policy", "human", "--batch-size", "abc"],
        2,
        "argument --batch-size: expected a positive integer",
    ),
    (
        "benchmark --policy-kwargs not an object",
        ["benchmark", "--policy", "human", "--policy-kwargs", "[1]"],
        2,
        "argument --policy-kwargs: expected a JSON object",
    ),
    (
        "benchmark unknown policy",
        ["benchmark", "--policy", "nosuch", "--scenes", "synthetic-mini"],
        2,
        "unknown policy 'nosuch'",
    ),
    (
        "benchmark missing scenes",
        ["benchmark", "--policy", "human", "--scenes", "/no/such"],
        2,
        "'/no/such': no such file or folder",
    ),
    ("train-il --steps abc", ["train-il", "--steps", "abc"], 2, "argument --steps: expected an integer, got 'abc'"),
    (
        "train-il --freeze-backbone maybe",
        ["train-il", "--freeze-backbone", "maybe"],
        2,
        "argument --freeze-backbone: expected true or false",
    ),
    (
        "train-il --steps 0",
        ["train-il", "--steps", "0", "--out", "{tmp}/il"],
        2,
        "ILConfig.steps must be a positive integer, got 0",
    ),
    (
        "train-il unknown branch",
        ["train-il", "--branch", "medium", "--out", "{tmp}/il"],
        2,
        "ILConfig.branch must be one of",
    ),
    (
        "train-rl --weights bad JSON",
        ["train-rl", "--weights", "{bad"],
        2,
        "argument --weights: expected a JSON object of RewardWeights fields",
    ),
    (
        "train-rl --weights unknown field",
        ["train-rl", "--weights", '{"speed": 1}'],
        2,
        "unknown RewardWeights field(s) ['speed']",
    ),
    (
        "train-rl --objective misspelt",
        ["train-rl", "--objective", "grpo", "--out", "{tmp}/rl"],
        2,
        "RLConfig.objective must be one of",
    ),
    (
        "evaluate (benchmark's alias) missing scenes",
        ["evaluate", "--policy", "human", "--scenes", "/no/such"],
        2,
        "'/no/such': no such file or folder",
    ),
    (
        "evaluate without --policy",
        ["evaluate", "--scenes", "{store}"],
        2,
        "the following arguments are required: --policy",
    ),
    ("analyze missing scenes", ["analyze", "a", "b", "--scenes", "/no/such"], 2, "'/no/such': no such file or folder"),
    (
        "render unknown token",
        ["render", "--scenes", "synthetic-mini", "--token", "nope", "--out", "{tmp}/x.png"],
        2,
        "unknown scene token 'nope'",
    ),
    (
        "render unknown plan",
        ["render", "--scenes", "synthetic-mini", "--plan", "fastest", "--out", "{tmp}/x.png"],
        2,
        "unknown plan 'fastest'",
    ),
    (
        "build-store missing source",
        ["build-store", "/no/such", "--out", "{tmp}/s.npz"],
        2,
        "'/no/such': no such file or folder",
    ),
    (
        "build-store --workers 0",
        ["build-store", "synthetic-mini", "--out", "{tmp}/s.npz", "--workers", "0"],
        2,
        "argument --workers",
    ),
    ("check-data missing folder", ["check-data", "--scenes", "/no/such"], 2, "/no/such: no such file or folder"),
    ("score a missing file", ["score", "/no/such.json"], 1, "/no/such.json: no such file"),
    (
        "generate --limit -1",
        ["generate", "--scenes", "synthetic-mini", "--out", "{tmp}/g", "--limit", "-1"],
        2,
        "argument --limit",
    ),
    (
        "generate unknown split",
        ["generate", "--scenes", "synthetic-nosuch", "--out", "{tmp}/g"],
        2,
        "unknown split 'synthetic-nosuch'",
    ),
    (
        "train-scorer one branch",
        ["train-scorer", "human", "--scenes", "synthetic-mini", "--limit", "2"],
        2,
        "needs at least two branches",
    ),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_the_cli_refuses_bad_input_with_its_exit_code_and_a_named_message(case, tmp_path):
    name, arguments, code, message = case
    store = _store(tmp_path) if any("{store}" in a for a in arguments) else None
    arguments = [a.replace("{tmp}", str(tmp_path)).replace("{store}", str(store)) for a in arguments]
    run = _cli(*arguments, cwd=tmp_path)
    assert run.returncode == code, run.stderr
    assert message in run.stderr and "Traceback" not in run.stderr


STUDY_CASES = [  # (study module, arguments, exit code, what stderr names)
    ("rq3_selection", ["a"], 2, "rq3_selection needs FAST SLOW pairs"),
    ("rq3_selection", ["a", "b", "--control", "vit"], 2, "--control takes NAME=FOLDER"),
    ("rq3_selection", ["a", "b", "--control", "vit=no/such/seed{seed}"], 2, "no saved planner at ['no/such/seed0']"),
    ("rq1_representations", ["a", "b", "c"], 2, "rq1_representations needs FAST SLOW pairs"),
    ("backbone_controls", ["resnet"], 2, "backbone_controls takes BACKBONE=FOLDER items"),
    ("backbone_controls", ["resnet=x"], 2, "it needs two BACKBONE=FOLDER items or --train"),
    ("eta1_diagnosis", ["a", "b", "c"], 2, "eta1_diagnosis needs FAST SLOW pairs"),
    ("rq3_gating", [], 2, "rq3_gating needs FAST SLOW planner folders"),
    ("bench_rl", ["--seeds", "0,x"], 2, "argument --seeds: expected comma-separated integers"),
    ("bench_rl", ["--recipes", "nope"], 2, "argument --recipes: expected recipe names"),
    ("bench_rl", ["--recipes", "recogdrive,recogdrive"], 2, "argument --recipes: expected recipe names"),
    ("human_per_tag", ["--splits", "synthetic-nope", "--out", "/dev/null"], 2, "unknown split 'synthetic-nope'"),
    ("pretrain_ablation", ["no/such/demo"], 2, "no/such/demo/fast/il: no finished IL run of a demo here"),
]


@pytest.mark.parametrize("case", STUDY_CASES, ids=[c[0] for c in STUDY_CASES])
def test_a_study_refuses_bad_input_with_its_exit_code_and_a_named_message(case, capsys):
    import importlib

    module, arguments, code, message = case
    assert importlib.import_module(f"experiments.{module}").main(arguments) == code
    assert message in capsys.readouterr().err


def _folder_with_a_bad_file(base_scene: dict, tmp_path: Path, break_it) -> Path:
    """scenes/a.json, b.json, c.json, with `break_it` applied to b's scene."""
    folder = tmp_path / "scenes"
    folder.mkdir()
    broken = copy.deepcopy(base_scene)
    break_it(broken)
    for name, scene in (("a", base_scene), ("b", broken), ("c", base_scene)):
        (folder / f"{name}.json").write_text(json.dumps({**scene, "name": name}))
    return folder


def test_a_bad_file_in_a_scene_folder_fails_its_own_row_and_the_rest_are_scored(base_scene, tmp_path):
    folder = _folder_with_a_bad_file(base_scene, tmp_path, _set("agents.0.states.0.t", -1))
    run = _cli(
        "benchmark", "--policy", "constant_velocity", "--scenes", str(folder), "--out", str(tmp_path / "r.parquet")
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert f"invalid: b: JsonSceneError: {folder / 'b.json'}: key 'agents[0].states[0].t'" in run.stderr
    assert "3 scenes, 1 invalid" in run.stdout


def test_a_bad_file_in_a_scene_folder_is_left_out_of_its_store_by_name_and_the_rest_are_stored(base_scene, tmp_path):
    folder = _folder_with_a_bad_file(base_scene, tmp_path, _delete("agents.0.states.0.x"))
    run = _cli("build-store", str(folder), "--out", str(tmp_path / "s.npz"), "--workers", "1")
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert f"scene 1 left out: JsonSceneError: {folder / 'b.json'}: key 'agents[0].states[0].x'" in run.stderr, (
        run.stderr
    )
    assert "wrote 2 scenes" in run.stdout and "1 could not be built" in run.stdout
    from navplan.sources.store import load_store

    assert [s.token for s in load_store(tmp_path / "s.npz")] == ["a", "c"]


def test_a_benchmark_whose_scenes_fail_exits_1_after_scoring_the_rest(tmp_path):
    module = tmp_path / "flaky.py"
    module.write_text(
        "import numpy as np\n"
        "def plan(obs):\n"
        "    if len(obs['ego_status']) == 1 and obs['ego_status'][0, 4] > 9:\n"
        "        raise ValueError('too fast for me')\n"
        "    if obs['ego_status'][:, 4].max() > 9:\n"
        "        raise ValueError('too fast for me')\n"
        "    return np.zeros((len(obs['ego_status']), 8, 3))\n"
    )
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "navplan.evaluation.cli",
            "benchmark",
            "--policy",
            "flaky:plan",
            "--scenes",
            "synthetic-mini",
            "--limit",
            "12",
            "--out",
            str(tmp_path / "f.parquet"),
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert "invalid: synthetic-mini-" in run.stderr and "ValueError: too fast for me" in run.stderr
    assert "12 scenes," in run.stdout and " 0 invalid" not in run.stdout


def test_a_planner_folder_with_broken_weights_or_config_is_named(tmp_path):
    folder = tmp_path / "planner"
    folder.mkdir()
    from navplan.envs.observation import OBSERVATION_VERSION

    (folder / "config.json").write_text(json.dumps({"observation_version": OBSERVATION_VERSION}))
    (folder / "model.safetensors").write_bytes(b"not safetensors")
    run = _cli(
        "benchmark",
        "--policy",
        str(folder),
        "--scenes",
        "synthetic-mini",
        "--limit",
        "1",
        "--out",
        str(tmp_path / "r.parquet"),
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert f"{folder / 'model.safetensors'}: cannot load the weights" in run.stderr, run.stderr
    from navplan.policies.planner import DiffusionPlanner, PlannerLoadError

    (folder / "config.json").write_text('{"branch": "fast", "layers": 3}')
    with pytest.raises(PlannerLoadError, match=re.escape(f"{folder / 'config.json'}: not a DiffusionPlanner config")):
        DiffusionPlanner.load(folder)
    (folder / "config.json").write_text("{}")  # a planner saved before agent history: refused by name
    with pytest.raises(
        PlannerLoadError, match=re.escape(f"{folder / 'config.json'}: trained on observation version 1")
    ):
        DiffusionPlanner.load(folder)


# --- NAVSIM metric caches -----------------------------------------------------------------------
def _cache_rows():
    """(id, how a copy of a real v2 cache is broken, what the message names)."""
    import lzma

    from navplan.data.nuplan_pickle import ARGS, record

    def truncated(source, target):
        target.write_bytes(source.read_bytes()[:2000])

    def not_lzma(source, target):
        target.write_bytes(b"plain bytes, not an xz stream")

    def another_class(source, target):
        target.write_bytes(lzma.compress(pickle.dumps({"not": "a metric cache"})))

    def unknown_global(source, target):
        target.write_bytes(lzma.compress(b"\x80\x05cthis.module\nEvilThing\n)\x81."))

    def rewrite(edit):
        def apply(source, target):
            from tests.metric_cache_fixtures import edited

            edited(source, target, edit)

        return apply

    def nan_pose(tree):
        states = tree.fields["trajectory"].args[0]
        states[7].fields["_car_footprint"].fields["rear_axle"].fields["x"] = float("nan")

    def future_field(tree):
        tree.fields["reactive_agents"] = []

    def drop_field(tree):
        del tree.fields["centerline"]

    def short_observation(tree):
        obs = tree.fields["observation"].fields
        obs["_detections_tracks"] = obs["_detections_tracks"][:30]

    def foreign_layer(tree):
        tree.fields["drivable_area_map"].args[1][0] = record("nuplan.common.maps.maps_datatypes.SemanticMapLayer", 4)

    def other_vehicle(tree):
        footprint = tree.fields["ego_state"].fields["_car_footprint"]
        params = footprint.fields["_vehicle_parameters"]
        params.fields[ARGS] = (1.9, 3.6, 1.0, 1.5, 2.7, "smart", "car", 1.5)

    return [
        ("truncated lzma", truncated, "truncated lzma stream"),
        ("not lzma", not_lzma, "not an lzma (.xz) stream"),
        ("a pickle of another class", another_class, "not a NAVSIM MetricCache (the pickle holds a dict)"),
        ("an unknown global", unknown_global, "global this.module.EvilThing is not allowed"),
        ("NaN poses", rewrite(nan_pose), "field trajectory.trajectory[7]._car_footprint.rear_axle.x: is nan"),
        ("a layout of another version", rewrite(future_field), "unknown fields ['reactive_agents']"),
        ("a missing field", rewrite(drop_field), "missing fields ['centerline']"),
        ("a short observation", rewrite(short_observation), "holds 30 steps, NAVSIM's scorer reads 41"),
        ("a foreign map layer", rewrite(foreign_layer), "layer 4 is not one NAVSIM's drivable map holds"),
        ("another vehicle", rewrite(other_vehicle), "navplan simulates the Pacifica"),
    ]


CACHE_ROWS = _cache_rows()


def _bad_cache(case, folder: Path) -> Path:
    from tests.conftest import METRIC_CACHES

    name, breaks, _ = case
    good = sorted((METRIC_CACHES / "v2").rglob("metric_cache.pkl"))[0]
    bad = folder / "log" / "unknown" / f"bad-{name.replace(' ', '-')}" / "metric_cache.pkl"
    bad.parent.mkdir(parents=True)
    breaks(good, bad)
    return bad


@pytest.mark.parametrize("case", CACHE_ROWS, ids=[c[0] for c in CACHE_ROWS])
def test_a_bad_metric_cache_is_refused_by_file_and_field(case, tmp_path):
    from navplan.data.metric_cache import MetricCacheError, read_metric_cache

    bad = _bad_cache(case, tmp_path)
    with pytest.raises(MetricCacheError) as raised:
        read_metric_cache(bad)
    assert str(bad) in str(raised.value) and case[2] in str(raised.value), str(raised.value)


def test_bad_caches_in_a_folder_are_named_and_the_rest_is_read_and_scored(tmp_path):
    from tests.conftest import METRIC_CACHES

    folder = tmp_path / "caches"
    for path in sorted((METRIC_CACHES / "v2").rglob("metric_cache.pkl"))[:2]:
        target = folder / path.relative_to(METRIC_CACHES / "v2")
        target.parent.mkdir(parents=True)
        target.write_bytes(path.read_bytes())
    for case in CACHE_ROWS:
        _bad_cache(case, folder)
    run = _cli("check-data", "--scenes", str(folder))
    assert run.returncode == 1 and "Traceback" not in run.stderr + run.stdout
    assert f"2 scenes would load; {len(CACHE_ROWS)} of {len(CACHE_ROWS) + 2} items failed" in run.stdout
    scored = _cli("benchmark", "--policy", "constant_velocity", "--scenes", str(folder), "--json")
    assert scored.returncode == 1 and "Traceback" not in scored.stderr, scored.stderr
    assert json.loads(scored.stdout)["scenes"] == 2
    for _, _, message in CACHE_ROWS:
        assert message in run.stdout and message in scored.stderr, message


def test_an_empty_cache_folder_says_what_it_looked_for(tmp_path):
    (tmp_path / "metadata").mkdir()
    (tmp_path / "metadata" / "x_metadata_node_0.csv").write_text("file_name\n")
    run = _cli("check-data", "--scenes", str(tmp_path))
    assert run.returncode == 1 and "Traceback" not in run.stderr + run.stdout
    assert "lists no metric cache files" in run.stdout + run.stderr


@pytest.mark.parametrize("command", ["check-data", "benchmark"])
def test_a_folder_of_no_known_format_lists_every_format_looked_for(tmp_path, command):
    (tmp_path / "notes.txt").write_text("not a scene")
    extra = ("--policy", "constant_velocity", "--out", str(tmp_path / "out.parquet")) if command == "benchmark" else ()
    run = _cli(command, "--scenes", str(tmp_path), *extra)
    text = run.stdout + run.stderr
    assert run.returncode != 0 and "Traceback" not in text
    for name in ("navsim_ref_scene", "Argoverse 2", "NAVSIM", "metric cache", ".npz"):
        assert name in text, name


USER_CODE = """
import numpy as np
from navplan.data.synthetic import generate_scene
from navplan.policies.base import Policy


class RaisesInInit(Policy):
    name = "raises_in_init"

    def __init__(self):
        raise RuntimeError("no GPU here")

    def plan(self, obs, scenes=None):
        return np.zeros((len(obs["ego_state"]), 8, 3))


class RaisesInPlan(Policy):
    name = "raises_in_plan"

    def plan(self, obs, scenes=None):
        raise ZeroDivisionError("bad batch")


class ExitsInPlan(Policy):
    name = "exits_in_plan"

    def plan(self, obs, scenes=None):
        raise SystemExit(3)


class TokenFails:
    name = "token_fails"

    def __len__(self):
        return 2

    def token(self, index):
        raise LookupError(f"no token {index}")

    def scene(self, index):
        return generate_scene("synthetic-mini", index)

    def index_of(self, token):
        return 0


class LenFails(TokenFails):
    def __len__(self):
        raise RuntimeError("the index is on a server")


class SceneFails(TokenFails):
    def token(self, index):
        return f"t{index}"

    def scene(self, index):
        raise MemoryError("too big")
"""
USER_FAILURES = [  # (id, benchmark arguments, what the one line names)
    (
        "policy raises at import",
        ["--policy", "broken_at_import:Planner"],
        "module 'broken_at_import' fails to import (RuntimeError: wrong CUDA)",
    ),
    (
        "policy raises in its constructor",
        ["--policy", "user_code:RaisesInInit"],
        "policy 'user_code:RaisesInInit': building it raised RuntimeError: no GPU here",
    ),
    (
        "policy raises in plan",
        ["--policy", "user_code:RaisesInPlan"],
        "policy 'raises_in_plan': plan() raised ZeroDivisionError: bad batch",
    ),
    (
        "policy exits in plan",
        ["--policy", "user_code:ExitsInPlan"],
        "policy 'exits_in_plan': plan() raised SystemExit: 3",
    ),
    (
        "source token raises",
        ["--scenes", "user_code:TokenFails"],
        "scenes 'user_code:TokenFails': token(0) raised LookupError: no token 0",
    ),
    (
        "source len raises",
        ["--scenes", "user_code:LenFails"],
        "scenes 'user_code:LenFails': __len__() raised RuntimeError: the index is on a server",
    ),
    (
        "source scene raises",
        ["--scenes", "user_code:SceneFails"],
        "scenes 'user_code:SceneFails': scene(0) raised MemoryError: too big",
    ),
]


@pytest.mark.parametrize("case", USER_FAILURES, ids=[c[0] for c in USER_FAILURES])
def test_a_users_code_that_fails_gives_one_line_and_the_traceback_only_with_debug(case, tmp_path):
    name, arguments, message = case
    (tmp_path / "user_code.py").write_text(USER_CODE)
    (tmp_path / "broken_at_import.py").write_text("raise RuntimeError('wrong CUDA')\n")
    base = {"--policy": "constant_velocity", "--scenes": "synthetic-mini"}
    base.update(dict(zip(arguments[::2], arguments[1::2], strict=True)))
    command = ["benchmark", *[x for pair in base.items() for x in pair], "--limit", "2", "--workers", "1"]
    command += ["--out", str(tmp_path / "out.parquet")]
    run = _cli(*command, cwd=tmp_path)
    assert run.returncode == 1, run.stderr[-2000:]
    assert message in run.stderr and "Traceback" not in run.stderr, run.stderr[-2000:]
    if "plan()" not in message and "scene(0)" not in message:  # those fail per scene: rows left out by name
        assert not (tmp_path / "out.parquet").exists()
    debug = _cli("--debug", *command[:-1], str(tmp_path / "debug.parquet"), cwd=tmp_path)
    assert debug.returncode != 0 and "Traceback" in debug.stderr


def _blocked_parent(tmp_path: Path) -> str:
    (tmp_path / "a_file").write_text("x")
    return str(tmp_path / "a_file" / "out")


OUTPUTS = [  # (id, command, how --out is made, what the one line says); none advises what cannot work
    (
        "benchmark into an existing folder",
        "benchmark",
        lambda t: (t / "res.parquet").mkdir() or str(t / "res.parquet"),
        "is a folder: the results table",
    ),
    (
        "benchmark under a file",
        "benchmark",
        lambda t: _blocked_parent(t) + ".parquet",
        "a_file is a file, not a folder",
    ),
    ("benchmark to a csv", "benchmark", lambda t: str(t / "res.csv"), "out must be a .parquet path"),
    (
        "store into an existing folder",
        "build-store",
        lambda t: (t / "s.npz").mkdir() or str(t / "s.npz"),
        "is a folder: a scene store is one file",
    ),
    ("store without .npz", "build-store", lambda t: str(t / "scenes.store"), "out must be a .npz path (a scene store)"),
    ("store under a file", "build-store", lambda t: _blocked_parent(t) + ".npz", "a_file is a file, not a folder"),
    (
        "score-vocab over a file",
        "score-vocab",
        lambda t: (t / "v.out").write_text("x") and str(t / "v.out"),
        "is a file: score-vocab writes a folder",
    ),
]


@pytest.mark.parametrize("case", OUTPUTS, ids=[c[0] for c in OUTPUTS])
def test_an_output_path_that_cannot_work_gets_the_true_reason(case, tmp_path):
    name, command, make, message = case
    out = make(tmp_path)
    arguments = {
        "benchmark": ["--policy", "constant_velocity", "--scenes", "synthetic-mini", "--limit", "2"],
        "build-store": ["synthetic-mini", "--limit", "2"],
        "score-vocab": ["--scenes", "synthetic-mini", "--limit", "2", "--vocab", str(tmp_path / "vocab.npy")],
    }[command]
    np.save(tmp_path / "vocab.npy", np.zeros((4, 8, 3)))
    run = _cli(command, *arguments, "--out", out)
    assert run.returncode != 0 and message in run.stderr and "Traceback" not in run.stderr, run.stderr[-1500:]
    assert "--overwrite" not in run.stderr  # it would not help


def test_navplan_score_keeps_a_gap_between_columns_and_exits_quietly_into_head():
    run = _cli("score", str(BASE), "--version", "v2")
    header = run.stdout.splitlines()[1].split()
    assert header[-2:] == ["EC", "EPDMS_one_stage"], header
    scenes = " ".join(str(p) for p in sorted(VECTORS.glob("p*.json")) if not p.name.endswith(".official.json"))
    piped = subprocess.run(
        f"{sys.executable} -m navplan.evaluation.cli score {scenes} --version both | head -1",
        shell=True,
        capture_output=True,
        text=True,
        executable="/bin/bash",
    )
    assert piped.stdout.count("\n") == 1 and "Broken pipe" not in piped.stderr and piped.stderr == "", piped.stderr
    status = subprocess.run(
        f"set -o pipefail; {sys.executable} -m navplan.evaluation.cli score {scenes} | head -1 >/dev/null",
        shell=True,
        executable="/bin/bash",
    )
    assert status.returncode == 0


def test_a_store_member_whose_header_claims_more_than_the_file_holds_is_refused(tmp_path):
    """A member's .npy header says 1,000 values; its data holds 10: refused on opening, by name."""
    import zipfile

    from navplan.data.synthetic import generate_scene
    from navplan.sources.store import StoreReader, write_store

    good = write_store([generate_scene("synthetic-mini", 0)], tmp_path / "good.npz")
    bad = tmp_path / "claims.npz"
    with zipfile.ZipFile(good) as source, zipfile.ZipFile(bad, "w") as target:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "ego_states.npy":
                header_end = data.index(b"\n") + 1
                header = data[:header_end].decode("latin-1")
                size = (len(data) - header_end) // 8
                claimed = header.replace(f"({size},)", "(1000,)")
                assert claimed != header
                data = claimed.encode("latin-1")[:header_end] + data[header_end:]
            target.writestr(info, data)
    with pytest.raises(StoreError, match=r"claims\.npz: member 'ego_states' unreadable"):
        StoreReader(bad)


def test_a_users_source_scene_that_breaks_the_checks_is_left_out_by_name(tmp_path):
    (tmp_path / "bad_source.py").write_text(
        textwrap.dedent("""
        import dataclasses
        from navplan.data.synthetic import generate_scene


        class OneBadScene:
            name = "one_bad"

            def __len__(self):
                return 2

            def token(self, index):
                return f"s{index}"

            def scene(self, index):
                scene = dataclasses.replace(generate_scene("synthetic-mini", index), token=f"s{index}")
                if index == 1:  # a lane polygon collapsed to a line
                    lane = dataclasses.replace(scene.map.lanes[0], polygon=scene.map.lanes[0].polygon[:2].repeat(2, 0))
                    lanes = (lane, *scene.map.lanes[1:])
                    scene = dataclasses.replace(scene, map=dataclasses.replace(scene.map, lanes=lanes))
                return scene

            def index_of(self, token):
                return int(token[1:])
        """)
    )
    out = tmp_path / "out.parquet"
    run = _cli(
        "benchmark",
        "--policy",
        "constant_velocity",
        "--scenes",
        "bad_source:OneBadScene",
        "--out",
        str(out),
        "--workers",
        "1",
        cwd=tmp_path,
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr[-1500:]
    assert "invalid: s1: SceneError: Scene.map.lanes[" in run.stderr and "has no area" in run.stderr
    assert [r["valid"] for r in pq.read_table(out, columns=["valid"]).to_pylist()] == [True, False]


def test_a_refused_reset_leaves_the_vector_env_as_it_was():
    import gymnasium as gym

    import navplan.envs  # noqa: F401

    config = {"scenes": "synthetic-mini", "scene_limit": 4}
    env = gym.make_vec("NavsimPlan-v0", num_envs=2, vectorization_mode="vector_entry_point", config=config)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="scene_tokens must hold scene tokens"):
        env.reset(options={"group_size": 2, "scene_tokens": [1, 2]})
    assert env.unwrapped.group_size == 1


def test_a_users_source_object_is_guarded_as_its_spec_would_be(tmp_path, monkeypatch):
    import importlib

    from navplan.core.object_spec import UserCodeError
    from navplan.evaluation.benchmark import evaluate

    (tmp_path / "user_code.py").write_text(USER_CODE)
    monkeypatch.syspath_prepend(str(tmp_path))
    source = importlib.import_module("user_code").TokenFails()  # an object, not a spec
    with pytest.raises(UserCodeError, match=r"user_code:TokenFails': token\(0\) raised LookupError: no token 0"):
        evaluate("constant_velocity", source, tmp_path / "out.parquet", progress=False)
