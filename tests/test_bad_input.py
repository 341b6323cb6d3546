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
from pathlib import Path

import numpy as np
import pytest

from navplan.envs.data.json_scene import JsonSceneError, load_json_scene
from navplan.envs.data.store import StoreError, load_store
from tests.conftest import VECTORS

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
    ("agent state with t = 1e9", _set("agents.0.states.0.t", 1e9), "agents[0].states[0].t': must lie in [0, 10.0] s"),
    ("agent state off the keyframe grid", _set("agents.0.states.1.t", 0.25), "must lie on the 0.5 s keyframe grid"),
    ("agent states out of order", _states_out_of_order, "agents[0].states[1].t': must increase"),
    ("agent state x NaN", _set("agents.0.states.0.x", float("nan")), "agents[0].states[0].x': must be a finite number"),
    (
        "agent state heading a string",
        _set("agents.0.states.0.heading", "north"),
        "agents[0].states[0].heading': has the wrong type str",
    ),
    ("agent with no states", _set("agents.0.states", []), "agents[0].states': needs at least one state"),
    ("agent of an unknown type", _set("agents.0.type", "spaceship"), "agents[0].type': unknown category 'spaceship'"),
    ("agent of negative length", _set("agents.0.length", -4.0), "agents[0].length': must be positive"),
    ("agent width infinite", _set("agents.0.width", float("inf")), "agents[0].width': must be a finite number"),
    ("agents not a list", _set("agents", {"a": 1}), "key 'agents': has the wrong type dict"),
    ("agent states a number", _set("agents.0.states", 5), "agents[0].states': has the wrong type int"),
    (
        "lane successors a number",
        _set("map.lanes.0.outgoing", 7),
        "map.lanes[0].outgoing': must be a list of ids, got 7",
    ),
    (
        "candidate of 5 poses",
        _set("candidates.0.poses", [[1.0, 0.0, 0.0]] * 5),
        "candidates[0].poses': must hold exactly 8 poses",
    ),
    (
        "previous plan of 9 poses",
        _set("candidates.0.previous_frame_poses", [[1.0, 0.0, 0.0]] * 9),
        "previous_frame_poses': must hold exactly 8",
    ),
    (
        "candidate pose NaN",
        _set("candidates.0.poses.3", [float("nan"), 0.0, 0.0]),
        "candidates[0].poses': holds NaN or inf",
    ),
    (
        "candidate pose a string",
        _set("candidates.0.poses.3", "ahead"),
        "candidates[0].poses': must be a list of [x, y, heading]",
    ),
    ("candidate without a name", _delete("candidates.0.name"), "candidates[0].name': is missing"),
    (
        "human trajectory of 3 poses",
        _set("human_trajectory", [[1.0, 0.0, 0.0]] * 3),
        "human_trajectory': must hold at least 8 poses",
    ),
    (
        "roadblock polygon NaN",
        _set("map.roadblocks.0.polygon.1", [float("nan"), 0.0]),
        "map.roadblocks[0].polygon': holds NaN or inf",
    ),
    (
        "roadblock polygon of 2 points",
        _set("map.roadblocks.0.polygon", [[0.0, 0.0], [1.0, 1.0]]),
        "map.roadblocks[0].polygon': must be [N>=3, 2]",
    ),
    ("lane polygon inf", _set("map.lanes.0.polygon.0", [float("inf"), 0.0]), "map.lanes[0].polygon': holds NaN or inf"),
    (
        "lane centreline of one point",
        _set("map.lanes.0.centerline", [[0.0, 0.0]]),
        "map.lanes[0].centerline': must be [N>=2, 2]",
    ),
    (
        "lane speed limit inf",
        _set("map.lanes.0.speed_limit_mps", float("inf")),
        "map.lanes[0].speed_limit_mps': must be a finite number",
    ),
    (
        "lane speed limit negative",
        _set("map.lanes.0.speed_limit_mps", -5.0),
        "map.lanes[0].speed_limit_mps': must be a finite number >= 0",
    ),
    (
        "lane speed limit a string",
        _set("map.lanes.0.speed_limit_mps", "fast"),
        "map.lanes[0].speed_limit_mps': must be a finite number",
    ),
    ("map missing", _delete("map"), "key 'map': is missing"),
    ("ego missing", _delete("ego"), "key 'ego': is missing"),
    ("ego speed NaN", _set("ego.vx", float("nan")), "key 'ego': holds NaN or inf"),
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
    [("", "not valid JSON"), ('{"format": ', "not valid JSON"), ("[1, 2]", "key '<root>': must be an object")],
    ids=["empty file", "truncated file", "a list"],
)
def test_an_unreadable_scene_file_is_refused_by_name(text, message, tmp_path):
    path = tmp_path / "broken.json"
    path.write_text(text)
    with pytest.raises(JsonSceneError, match=message):
        load_json_scene(path)


def test_a_lane_with_speed_limit_zero_is_scored(base_scene, tmp_path):
    """Once a crash: PDM-Closed's zero-speed proposals took shapely.ops, which was not imported."""
    from navplan.envs.scoring.scorer import score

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
    from navplan.envs.data.store import load_store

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

    from navplan.envs.data.nuplan_pickle import ARGS, record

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
    from navplan.envs.data.metric_cache import MetricCacheError, read_metric_cache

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
