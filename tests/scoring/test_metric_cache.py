"""NAVSIM's own metric caches in, NAVSIM's own numbers out: every candidate of the 40 reference scenes
scored from the `metric_cache.pkl` files NAVSIM wrote (v1.1 and v2.2), against the scores NAVSIM's
`pdm_score` gave from exactly those files (`tests/fixtures/navsim_metric_cache/`)."""

from __future__ import annotations

import copy
import json
import math
import pickle
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import navplan.envs  # noqa: F401  (registers the envs)
from navplan.data.json_scene import load_json_scene
from navplan.data.metric_cache import MetricCacheError, read_metric_cache
from navplan.data.metric_cache_files import find_metric_caches
from navplan.data.scene import SceneError
from navplan.scoring.cache import ScoringCache
from navplan.scoring.navsim_compat import V1_COLUMNS, V2_COLUMNS, V2_EXTRA, load_metric_cache, pdm_score
from navplan.scoring.scorer import score
from navplan.sources.catalog import open_source
from navplan.sources.store import load_store_entries, scenes_equal
from tests.conftest import METRIC_CACHES, REPO, vector_candidates, vector_file
from tests.metric_cache_fixtures import edited

OFFICIAL = sorted((METRIC_CACHES / "scores").glob("*.scores.json"))
assert len(OFFICIAL) == 40, "expected NAVSIM's scores of the 40 reference scenes"
DISCRETE = {"v1": ("NC", "DAC", "DDC", "TTC", "C"), "v2": ("NC", "DAC", "DDC", "TLC", "TTC", "LK", "HC", "EC")}
AGGREGATE = {"v1": ("PDMS", "PDMS"), "v2": ("EPDMS", "EPDMS_one_stage")}


def _candidates(name: str):
    return vector_candidates(name)[1:]


@pytest.mark.parametrize("path", OFFICIAL, ids=[p.name.split(".")[0] for p in OFFICIAL])
@pytest.mark.parametrize("version", ["v1", "v2"])
def test_every_candidate_scored_from_navsims_cache_matches_navsim(path, version):
    official = json.loads(path.read_text())
    scene = read_metric_cache(METRIC_CACHES / official["metric_cache"][version]["path"])
    plans, previous = _candidates(official["scene"])
    result = score(scene, plans, version, previous_plans=previous if version == "v2" else None)
    block = official[version]
    for i, expected in enumerate(block["candidates"]):
        for name in DISCRETE[version]:
            want, got = expected[name], float(getattr(result, name)[i])
            if want is None:
                assert math.isnan(got), f"{expected['name']} {name}: NAVSIM has none"
            else:
                assert got == want, f"{expected['name']} {name}"
        ours, theirs = AGGREGATE[version]
        assert abs(result.EP[i] - expected["EP"]) <= 1e-6, f"{expected['name']} EP"
        assert abs(getattr(result, ours)[i] - expected[theirs]) <= 1e-6, f"{expected['name']} {ours}"
    cache = ScoringCache(scene)
    assert sorted(cache.route_lane_ids) == sorted(block["route_lane_ids"])
    assert abs(cache.centerline.length - block["centerline_length_m"]) < 1e-6
    poses = cache.pdm_closed(version).poses[::5][:9]  # the cached trajectory, never planned again
    assert np.abs(poses - np.array(block["pdm_closed"]["rear_axle_xyh_every_0p5s"])).max() < 1e-9


def test_caches_load_without_navsim_and_without_numpy_deprecation_warnings():
    files = find_metric_caches(METRIC_CACHES / "v1") + find_metric_caches(METRIC_CACHES / "v2")
    assert len(files) == 80
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy.core.* names in the pickles must not warn
        scenes = [read_metric_cache(f) for f in files[::8]]
    assert {s.scoring_inputs.version for s in scenes} == {"v1", "v2"}
    assert "navsim" not in sys.modules and "nuplan" not in sys.modules


def test_the_cache_gives_the_scene_navsim_cached():
    official = json.loads((METRIC_CACHES / "scores" / "p28_straight_mixed.scores.json").read_text())
    reference = load_json_scene(vector_file("p28_straight_mixed")).scene
    scene = read_metric_cache(METRIC_CACHES / official["metric_cache"]["v2"]["path"])
    assert scene.token == official["metric_cache"]["token"] and scene.log_name == "p28_straight_mixed"
    assert scene.frame_type == "original" and scene.source == "metric_cache"
    np.testing.assert_allclose(scene.ego_states, reference.ego_states, atol=1e-12)  # the past trajectory
    np.testing.assert_allclose(scene.previous_ego, reference.previous_ego, atol=1e-12)
    np.testing.assert_allclose(scene.human_future, reference.human_future[:8], atol=1e-12)
    assert set(scene.agent_ids) <= set(reference.agent_ids)
    # 10 Hz steps as cached: the keyframes are the reference's own 2 Hz states
    for i, track in enumerate(scene.agent_ids):
        j = reference.agent_ids.index(track)
        keys = np.flatnonzero(reference.agent_valid[j, :9])
        np.testing.assert_allclose(scene.agent_poses[i, keys * 5, :2], reference.agent_poses[j, keys, :2], atol=1e-9)
    assert scene.agent_history_times is None  # these scenes' logs hold no past agents
    synthetic = read_metric_cache(next((METRIC_CACHES / "v2" / "s4_ttc_stopped_lead").rglob("metric_cache.pkl")))
    assert synthetic.frame_type == "synthetic" and synthetic.human_future is None


def test_past_detections_become_the_agents_history(tmp_path):
    source = find_cache_of("p28_straight_mixed")

    def add_past(tree):  # two past frames at 2 Hz: the objects of the cached frames at 0.5 and 1.0 s
        frames = tree.fields["observation"].fields["_detections_tracks"]
        past = []
        for step, stamp in ((5, 9_000_000), (10, 9_500_000)):
            frame = copy.deepcopy(frames[step])
            for obj in frame.fields["tracked_objects"].fields["tracked_objects"]:
                obj.fields["_metadata"].fields["timestamp_us"] = stamp
            past.append(frame)
        tree.fields["past_detections_tracks"] = past

    scene = read_metric_cache(
        edited(source, tmp_path / "log" / "unknown" / source.parent.name / "metric_cache.pkl", add_past)
    )
    np.testing.assert_allclose(scene.agent_history_times, [-1.0, -0.5])
    np.testing.assert_array_equal(scene.agent_history_valid, scene.agent_valid[:, [5, 10]])
    present = scene.agent_valid[:, 5]
    np.testing.assert_allclose(scene.agent_history_poses[present, 0], scene.agent_poses[present, 5])
    obs = gym.make("NavsimPlan-v0", config={"version": "v2", "scenes": str(scene_folder(tmp_path))}).reset(seed=0)[0]
    assert obs["agents_history_mask"][:, 2:].sum() > 0  # the slots at -1.0 and -0.5 s


def scene_folder(tmp_path):
    return tmp_path / "log"


def find_cache_of(name: str, version: str = "v2"):
    official = json.loads((METRIC_CACHES / "scores" / f"{name}.scores.json").read_text())
    return METRIC_CACHES / official["metric_cache"][version]["path"]


def test_a_folder_its_index_one_file_and_a_list_are_the_same_caches():
    folder = open_source(METRIC_CACHES / "v2")
    index = open_source(METRIC_CACHES / "v2" / "metadata" / "v2_metadata_node_0.csv")
    assert sorted(folder.token(i) for i in range(len(folder))) == sorted(index.token(i) for i in range(len(index)))
    files = find_metric_caches(METRIC_CACHES / "v2")[:3]
    listed = open_source([str(f) for f in files])
    assert [listed.token(i) for i in range(3)] == [f.parent.name for f in files]
    assert len(open_source(files[0])) == 1
    one = listed.scene(1)
    assert scenes_equal([one], [folder.scene(folder.index_of(one.token))])


def test_a_cache_scores_its_own_version_and_refuses_the_other_by_name():
    scene = read_metric_cache(find_metric_caches(METRIC_CACHES / "v1")[0])
    with pytest.raises(SceneError, match=f"{scene.token}.*NAVSIM v1 metric cache.*v1 only"):
        score(scene, np.zeros((1, 8, 3)), "v2")


def test_pdm_score_returns_navsims_columns_for_a_group_of_trajectories():
    official = json.loads((METRIC_CACHES / "scores" / "p13_straight_adjacent.scores.json").read_text())
    plans, previous = _candidates("p13_straight_adjacent")
    expected_columns = {"v1": list(V1_COLUMNS.values()), "v2": [*V2_COLUMNS.values(), *V2_EXTRA]}
    for version, columns in expected_columns.items():
        cache = load_metric_cache(METRIC_CACHES / official["metric_cache"][version]["path"])
        frame = pdm_score(cache, plans, previous_trajectories=previous if version == "v2" else None)
        assert list(frame.columns) == columns and len(frame) == len(plans)
        theirs = [c["EPDMS_one_stage" if version == "v2" else "PDMS"] for c in official[version]["candidates"]]
        np.testing.assert_allclose(frame["score"], theirs, atol=1e-6, rtol=0)
        np.testing.assert_array_equal(
            frame["no_at_fault_collisions"], [c["NC"] for c in official[version]["candidates"]]
        )
    candidates = official["v2"]["candidates"]  # NAVSIM's own PDMResults fields, from the last frame
    np.testing.assert_allclose(frame["pdm_score"], [c["pdm_score_without_EC"] for c in candidates], atol=1e-6, rtol=0)
    np.testing.assert_allclose(
        frame["multiplicative_metrics_prod"], [c["debug"]["multiplicative_metrics_prod"] for c in candidates], atol=0
    )


def test_the_env_rewards_with_the_caches_score(tmp_path):
    env = gym.make("NavsimPlan-v0", config={"version": "v2", "scenes": str(METRIC_CACHES / "v2")})
    check_env(env.unwrapped, skip_render_check=True)
    official = json.loads((METRIC_CACHES / "scores" / "p05_straight_lead.scores.json").read_text())
    token = official["metric_cache"]["token"]
    plans, _ = _candidates("p05_straight_lead")
    obs, info = env.reset(seed=0, options={"scene_token": token})
    assert info["scene_token"] == token and obs["map_mask"].sum() == 0  # a cache holds no lane centrelines
    _, reward, terminated, _, info = env.step(plans[2].astype(np.float32))
    expected = official["v2"]["candidates"][2]
    assert terminated and abs(info["EP"] - expected["EP"]) < 1e-5 and info["NC"] == expected["NC"]
    wrong = gym.make("NavsimPlan-v0", config={"version": "v1", "scenes": str(METRIC_CACHES / "v2")})
    with pytest.raises(SceneError, match="scores v2 only"):
        wrong.reset(seed=0)


FEATURES = """
import numpy as np
from gymnasium import spaces

class Tokens:
    observation_space = spaces.Dict({"camera": spaces.Box(-1.0, 1.0, (2, 3), np.float32)})

    def __call__(self, token):
        value = (int(token[:4], 16) % 100) / 100.0
        return {"camera": np.full((2, 3), value, np.float32)}
"""


def test_a_users_features_join_the_observation_by_token(tmp_path, monkeypatch):
    (tmp_path / "my_features.py").write_text(FEATURES)
    monkeypatch.syspath_prepend(str(tmp_path))
    config = {"version": "v2", "scenes": str(METRIC_CACHES / "v2"), "features": "my_features:Tokens"}
    env = gym.make("NavsimPlan-v0", config=config)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert obs["camera"].shape == (2, 3) and obs["camera"][0, 0] == (int(info["scene_token"][:4], 16) % 100) / 100.0
    vector = gym.make_vec("NavsimPlan-v0", num_envs=2, vectorization_mode="vector_entry_point", config=config)
    assert vector.reset(seed=0)[0]["camera"].shape == (2, 2, 3)


def test_a_store_built_from_caches_keeps_what_the_caches_hold(tmp_path):
    out = tmp_path / "caches.npz"
    done = subprocess.run(
        [sys.executable, "-m", "navplan.evaluation.cli", "build-store", str(METRIC_CACHES / "v2"), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert done.returncode == 0, done.stderr
    stored, _ = load_store_entries(out)
    source = open_source(METRIC_CACHES / "v2")
    assert scenes_equal(stored, [source.scene(source.index_of(s.token)) for s in stored])
    plans, previous = _candidates("p31_intersection_through_red")
    official = json.loads((METRIC_CACHES / "scores" / "p31_intersection_through_red.scores.json").read_text())
    scene = next(s for s in stored if s.token == official["metric_cache"]["token"])
    result = score(scene, plans, "v2", previous_plans=previous)
    np.testing.assert_array_equal(result.TLC, [c["TLC"] for c in official["v2"]["candidates"]])


def test_score_on_caches_prints_navsims_layout(tmp_path):
    plans = {}
    for name in ("p05_straight_lead", "av2_adcf7d18_j11"):
        official = json.loads((METRIC_CACHES / "scores" / f"{name}.scores.json").read_text())
        item = load_json_scene(vector_file(name))
        plans[official["metric_cache"]["token"]] = [
            {"name": c.name, "poses": c.poses.tolist(), "previous_poses": c.previous_poses.tolist()}
            for c in item.candidates
        ]
    path = tmp_path / "plans.json"
    path.write_text(json.dumps(plans))
    caches = [str(find_cache(token)) for token in plans]
    done = subprocess.run(
        [sys.executable, "-m", "navplan.evaluation.cli", "score", *caches, "--plans", str(path), "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert done.returncode == 0, done.stderr
    for line in done.stdout.splitlines():
        printed = json.loads(line)
        official = next(
            json.loads(p.read_text())
            for p in OFFICIAL
            if json.loads(p.read_text())["metric_cache"]["token"] == printed["scene"]
        )
        assert set(printed) == {"scene", "v2"}  # a v2 cache: its own version
        for got, want in zip(printed["v2"]["candidates"], official["v2"]["candidates"], strict=True):
            assert got["name"] == want["name"] and got["NC"] == want["NC"] and got["EC"] == want["EC"]
            assert abs(got["EPDMS_one_stage"] - want["EPDMS_one_stage"]) < 1e-6


def find_cache(token: str):
    return next(p for p in (METRIC_CACHES / "v2").rglob("metric_cache.pkl") if p.parent.name == token)


class _Evil:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.target}",))


def test_a_cache_that_would_run_code_is_refused_before_it_runs(tmp_path):
    import lzma

    target = tmp_path / "ran"
    folder = tmp_path / "log" / "unknown" / "tok"
    folder.mkdir(parents=True)
    (folder / "metric_cache.pkl").write_bytes(lzma.compress(pickle.dumps(_Evil(target))))
    with pytest.raises(MetricCacheError, match="posix.system|os.system.*not allowed"):
        read_metric_cache(folder / "metric_cache.pkl")
    assert not target.exists()


def test_the_readme_metric_cache_example_runs_verbatim():
    text = (REPO / "README.md").read_text()
    block = text.split("<!-- metric-cache:start -->", 1)[1].split("<!-- metric-cache:end -->", 1)[0]
    code = textwrap.dedent(block.split("```python", 1)[1].split("```", 1)[0])
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split()[:3] == ["no_at_fault_collisions", "ego_progress", "score"]
    group = np.zeros((16, 8, 3))
    group[:, :, 0] = np.linspace(1.0, 16.0, 16)[:, None] * np.arange(1, 9) * 0.5
    expected = pdm_score(load_metric_cache(find_cache_of("p13_straight_adjacent")), group)["score"][:3]
    printed = [float(line.split()[-1]) for line in run.stdout.strip().splitlines()[1:]]
    np.testing.assert_allclose(printed, expected.round(3), atol=1e-9)


@pytest.mark.parametrize(("stamp_us", "paired"), [(9_520_000, True), (9_470_000, True), (9_400_000, False)])
def test_ec_pairs_the_logged_frame_about_half_a_second_before(tmp_path, stamp_us, paired):
    """Logged frames are about, not exactly, 0.5 s apart: NAVSIM pairs a frame with the one before it
    when 0 < dt < 0.55 s and compares the rollouts round(dt / 0.1) steps apart."""
    source = find_cache_of("p28_straight_mixed")
    exact = read_metric_cache(source)
    assert exact.timestamp_us == 10_000_000

    def jitter(tree):
        previous = tree.fields["past_human_trajectory"].args[0][-2]  # the frame at 9.5 s
        previous.fields["_time_point"].fields["time_us"] = stamp_us

    scene = read_metric_cache(
        edited(source, tmp_path / "log" / "unknown" / source.parent.name / "metric_cache.pkl", jitter)
    )
    plans, previous = _candidates("p28_straight_mixed")
    if paired:  # the same state, so the same EC: the offset rounds to 5 steps either way
        ours = score(scene, plans, "v2", previous_plans=previous)
        np.testing.assert_array_equal(ours.EC, score(exact, plans, "v2", previous_plans=previous).EC)
        assert np.all(np.isfinite(ours.EC))
    else:
        with pytest.raises(ValueError, match="no previous ego state"):
            score(scene, plans, "v2", previous_plans=previous)
