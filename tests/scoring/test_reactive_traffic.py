"""Reactive traffic as NAVSIM v2.2 scores with it: every candidate of the 40 reference scenes scored
among IDM vehicles, from NAVSIM's own v2 metric caches and from the JSON scenes they were cached
from, against the scores NAVSIM's `NavsimIDMTrafficAgents` gave
(`tests/fixtures/navsim_metric_cache/scores_reactive/`), and the vehicles' own motion against theirs."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import navplan.envs  # noqa: F401  (registers the envs)
from navplan.data.json_scene import load_json_scene
from navplan.data.metric_cache import read_metric_cache
from navplan.data.scene import SceneError
from navplan.evaluation.score_files import run as run_score
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score, score_many
from navplan.scoring.traffic.rollout import roll_out_traffic
from navplan.scoring.vocabulary import score_vocabulary
from navplan.sources.store import load_store, write_store
from tests.conftest import METRIC_CACHES, REPO, vector_candidates, vector_file

REACTIVE = sorted((METRIC_CACHES / "scores_reactive").glob("*.scores.json"))
assert len(REACTIVE) == 40, "expected NAVSIM's reactive scores of the 40 reference scenes"
NAMES = [p.name.split(".")[0] for p in REACTIVE]
DISCRETE = ("NC", "DAC", "DDC", "TLC", "TTC", "LK", "HC", "EC")


def official(name: str) -> dict:
    return json.loads((METRIC_CACHES / "scores_reactive" / f"{name}.scores.json").read_text())


candidates = vector_candidates


def cache_of(name: str) -> ScoringCache:
    """NAVSIM's v2 cache of the scene, its lanes from the scene's own map: NAVSIM's run answered its
    map API with that map (the cache holds only the map's name)."""
    scene = read_metric_cache(METRIC_CACHES / official(name)["metric_cache"]["v2"]["path"])
    return ScoringCache(scene, agent_lanes=load_json_scene(vector_file(name)).scene.map)


def assert_matches_navsim(result, block: dict) -> None:
    for i, expected in enumerate(block["candidates"]):
        for name in DISCRETE:
            want, got = expected[name], float(getattr(result, name)[i])
            if want is None:
                assert math.isnan(got), f"{expected['name']} {name}: NAVSIM has none"
            else:
                assert got == want, f"{expected['name']} {name}"
        assert abs(result.EP[i] - expected["EP"]) <= 1e-6, f"{expected['name']} EP"
        assert abs(result.EPDMS[i] - expected["EPDMS_one_stage"]) <= 1e-6, f"{expected['name']} EPDMS"


JSON_SCENES = [n for n in NAMES if not n.startswith("av2")] + ["av2_7fab2350_j05", "av2_adcf7d18_j11"]
"""The scene path (PDM-Closed planned, agents interpolated by navplan) on the generated scenes and two AV2
windows; the caches carry all 40."""


@pytest.mark.parametrize(
    ("source", "name"), [("metric_cache", n) for n in NAMES] + [("json_scene", n) for n in JSON_SCENES]
)
def test_every_candidate_scored_among_reactive_traffic_matches_navsim(name, source):
    scene, plans, previous = candidates(name)
    target = cache_of(name) if source == "metric_cache" else scene
    result = score(target, plans, "v2", previous_plans=previous, traffic_agents="reactive")
    assert_matches_navsim(result, official(name)["v2"])


def test_the_reactive_parity_is_not_log_replays():
    """NAVSIM's reactive and log-replay scores of the same caches disagree on 29 candidates (NC, TTC or
    EP), so matching both (here and in `test_metric_cache.py`) cannot come from scoring one way; on one
    of those candidates navplan's two modes disagree the same way."""
    theirs = set()
    for name in NAMES:
        replay = json.loads((METRIC_CACHES / "scores" / f"{name}.scores.json").read_text())["v2"]["candidates"]
        for a, b in zip(replay, official(name)["v2"]["candidates"], strict=True):
            if any(a[k] != b[k] for k in ("NC", "TTC")) or abs(a["EP"] - b["EP"]) > 1e-9:
                theirs.add((name, a["name"]))
    assert len(theirs) == 29
    cache = cache_of("p13_straight_adjacent")
    _, plans, _ = candidates("p13_straight_adjacent")
    names = [c["name"] for c in official("p13_straight_adjacent")["v2"]["candidates"]]
    base, moved = score(cache, plans, "v2"), score(cache, plans, "v2", traffic_agents="reactive")
    ours = {
        ("p13_straight_adjacent", names[i]) for i in np.flatnonzero((base.NC != moved.NC) | (base.TTC != moved.TTC))
    }
    assert ours and ours == {t for t in theirs if t[0] == "p13_straight_adjacent"}


@pytest.mark.parametrize(
    "name", [n for n in NAMES if official(n)["traffic_agents_policy"]["scene_vehicles"]["idm_agents"]]
)
def test_the_vehicles_move_as_navsims_reactive_policy_moved_them(name):
    """Which vehicles become IDM agents, and every vehicle's box centre, heading and speed at 0.5 s ...
    4 s in each candidate's own simulation, against NAVSIM's record of them."""
    block = official(name)
    cache = cache_of(name)
    _, plans, _ = candidates(name)
    vehicles = cache.traffic.vehicles
    ids = cache.scene.agent_ids
    assert sorted(ids[r] for r in vehicles.rows) == sorted(
        block["traffic_agents_policy"]["scene_vehicles"]["idm_agents"]
    )
    states = score(cache, plans, "v2").states
    poses, speeds, alive, _ = roll_out_traffic(vehicles, states)
    agents = cache.traffic.plan_agents(states)
    row_of = {ids[r]: i for i, r in enumerate(vehicles.rows)}
    steps = 5 * np.arange(1, 9)
    for k, candidate in enumerate(block["v2"]["candidates"]):
        recorded = candidate["debug"]["vehicle_agents_every_0p5s"]
        for row in vehicles.vehicle_rows:
            track = ids[row]
            present = agents.valid[k, row, steps]
            if track not in recorded:
                assert not present.any(), f"{candidate['name']}: {track} is in no frame NAVSIM returned"
                continue
            expected = recorded[track]
            assert present.tolist() == [e is not None for e in expected], f"{candidate['name']}: {track} present"
            for s, e in zip(steps, expected, strict=True):
                if e is None:
                    continue
                assert np.abs(agents.centers[k, row, s] - e[:2]).max() < 1e-5, f"{candidate['name']}: {track} at {s}"
                if track in row_of:
                    i = row_of[track]
                    assert abs((poses[k, i, s, 2] - e[2] + np.pi) % (2 * np.pi) - np.pi) < 1e-5
                    assert abs(speeds[k, i, s] - e[3]) < 1e-5
                    assert alive[k, i, s]


def test_each_plan_meets_its_own_traffic_whatever_it_is_batched_with():
    cache = cache_of("p13_straight_adjacent")
    _, plans, previous = candidates("p13_straight_adjacent")
    together = score(cache, plans, "v2", previous_plans=previous, traffic_agents="reactive")
    for i in range(len(plans)):
        alone = score(cache, plans[i : i + 1], "v2", previous_plans=previous[i : i + 1], traffic_agents="reactive")
        assert alone.EPDMS[0] == together.EPDMS[i] and alone.NC[0] == together.NC[i]
    other = cache_of("s4_ttc_stopped_lead")
    other_plans = candidates("s4_ttc_stopped_lead")[1]
    grouped = score_many([(cache, plans[:3]), (other, other_plans)], "v2", traffic_agents="reactive")
    for got, want in (
        (grouped[0], score(cache, plans[:3], "v2", traffic_agents="reactive")),
        (grouped[1], score(other, other_plans, "v2", traffic_agents="reactive")),
    ):
        np.testing.assert_array_equal(got.NC, want.NC)
        np.testing.assert_allclose(got.EPDMS, want.EPDMS, atol=1e-12)


def test_reactive_traffic_is_navsim_v2s_and_a_cache_needs_the_maps_lanes(monkeypatch):
    scene, plans, _ = candidates("p05_straight_lead")
    with pytest.raises(ValueError, match="traffic_agents='reactive' is NAVSIM v2.2's"):
        score(scene, plans, "v1", traffic_agents="reactive")
    with pytest.raises(ValueError, match=r"traffic_agents: expected one of \['non_reactive', 'reactive'\], got 'idm'"):
        score(scene, plans, "v2", traffic_agents="idm")
    monkeypatch.delenv("NUPLAN_MAPS_ROOT", raising=False)
    cached = read_metric_cache(METRIC_CACHES / official("p05_straight_lead")["metric_cache"]["v2"]["path"])
    score(cached, plans, "v2")  # log replay needs no map
    with pytest.raises(SceneError, match=r"lanes of nuPlan map 'stub_map'.*NUPLAN_MAPS_ROOT"):
        score(cached, plans, "v2", traffic_agents="reactive")


def test_a_store_of_caches_keeps_which_tracks_the_current_frame_holds(tmp_path):
    """A track seen in one keyframe fills every interpolated step of a cache, t = 0 included, but is not
    in the log's current frame: reactive traffic never starts it (av2_adcf7d18_j19 has two)."""
    name = "av2_adcf7d18_j19"
    path = METRIC_CACHES / official(name)["metric_cache"]["v2"]["path"]
    store = tmp_path / "caches.npz"
    write_store([read_metric_cache(path)], store)
    stored = load_store(store)[0]
    fresh = read_metric_cache(path)
    assert (~fresh.scoring_inputs.agent_now & fresh.agent_valid[:, 0]).sum() >= 2
    np.testing.assert_array_equal(stored.scoring_inputs.agent_now, fresh.scoring_inputs.agent_now)
    _, plans, previous = candidates(name)
    lanes = load_json_scene(vector_file(name)).scene.map
    result = score(
        ScoringCache(stored, agent_lanes=lanes), plans, "v2", previous_plans=previous, traffic_agents="reactive"
    )
    assert_matches_navsim(result, official(name)["v2"])


def test_the_envs_take_traffic_agents_from_their_config():
    name = "p13_straight_adjacent"
    scene, plans, _ = candidates(name)
    expected = score(scene, plans, "v2", traffic_agents="reactive")
    config = {"version": "v2", "traffic_agents": "reactive", "scenes": str(vector_file(name)), "human_filter": True}
    env = gym.make("NavsimPlan-v0", config=config)
    env.reset(seed=0)
    np.testing.assert_allclose(env.unwrapped.score(plans).EPDMS, expected.EPDMS, atol=1e-12)
    _, reward, *_ = env.step(plans[0])
    assert reward == pytest.approx(float(expected.EPDMS[0]), abs=1e-12)
    vector = gym.make_vec("NavsimPlan-v0", num_envs=2, vectorization_mode="vector_entry_point", config=config)
    vector.reset(seed=0)
    _, rewards, *_ = vector.step(np.stack([plans[2], plans[2]]))
    np.testing.assert_allclose(rewards, expected.EPDMS[2], atol=1e-12)
    with pytest.raises(ValueError, match="config traffic_agents"):
        gym.make("NavsimPlan-v0", config={**config, "version": "v1"})
    two_stage = gym.make(
        "NavsimPlan-v0", config={"version": "v2-two-stage", "scenes": "synthetic-hard", "scene_limit": 2}
    )
    assert two_stage.unwrapped.config.traffic_policy == "reactive"


def test_score_and_score_vocab_take_traffic_agents(tmp_path):
    name = "p28_straight_mixed"
    scene, plans, _ = candidates(name)
    command = [sys.executable, "-m", "navplan.evaluation.cli", "score", str(vector_file(name)), "--version", "v2"]
    printed = subprocess.run(
        [*command, "--json", "--traffic-agents", "reactive"], capture_output=True, text=True, cwd=REPO
    )
    assert printed.returncode == 0, printed.stderr
    rows = json.loads(printed.stdout)["v2"]["candidates"]
    for got, want in zip(rows, official(name)["v2"]["candidates"], strict=True):
        assert got["NC"] == want["NC"] and abs(got["EPDMS_one_stage"] - want["EPDMS_one_stage"]) < 1e-6
    with pytest.raises(ValueError, match="NAVSIM v2.2's policy"):
        run_score([str(vector_file(name))], "v1", True, traffic_agents="reactive")
    cache = ScoringCache(scene)
    vocab = score_vocabulary(cache, plans, ("v2",), traffic_agents="reactive")["v2"]
    alone = score(cache, plans, "v2", traffic_agents="reactive")
    for metric in ("NC", "TTC", "EP"):
        np.testing.assert_allclose(vocab[metric], getattr(alone, metric), atol=1e-12)
    assert (vocab["NC"] != score(cache, plans, "v2").NC).any()  # p28: IDM's motion changes collisions


def test_a_caches_lanes_come_from_the_nuplan_map_it_names(tmp_path, monkeypatch):
    """NAVSIM loads the map of a cache's `MapParameters` from `NUPLAN_MAPS_ROOT`; so does navplan, the
    lanes and connectors (with their baselines and speed limits) around the ego."""
    from dataclasses import replace

    from tests.nuplan_fixtures import ORIGIN, fixture_world, write_map_root

    root = write_map_root(tmp_path / "maps", fixture_world())
    monkeypatch.setenv("NUPLAN_MAPS_ROOT", str(root))
    cached = read_metric_cache(METRIC_CACHES / official("p05_straight_lead")["metric_cache"]["v2"]["path"])
    ego = np.zeros(7)
    ego[:3] = (ORIGIN[0] + 50, ORIGIN[1] + 1.75, 0.0)
    here = replace(
        cached, map_name="us-nv-las-vegas-strip", ego_states=np.concatenate([cached.ego_states[:-1], ego[None]])
    )
    lanes = ScoringCache(here).agent_lanes
    assert sorted(lane.id for lane in lanes.lanes) == ["11", "12", "21", "22", "31", "32"]
    assert {lane.id for lane in lanes.lanes if lane.connector} == {"31", "32"}
    assert all(lane.speed_limit_mps == pytest.approx(13.4) for lane in lanes.lanes)
    assert len(lanes.intersections) == 1


def test_a_benchmark_among_reactive_traffic_is_its_own_run(tmp_path, monkeypatch):
    """Reactive and log-replay rows never mix in one output; on metric caches without a map root the
    run is refused before any scene is scored."""
    from navplan.core.fingerprint import FingerprintMismatch
    from navplan.evaluation.benchmark import evaluate

    out = tmp_path / "rows.parquet"
    replay = evaluate("constant_velocity", str(vector_file("p28_straight_mixed")), out, progress=False)
    with pytest.raises(FingerprintMismatch):
        evaluate(
            "constant_velocity", str(vector_file("p28_straight_mixed")), out, progress=False, traffic_agents="reactive"
        )
    reactive = evaluate(
        "constant_velocity",
        str(vector_file("p28_straight_mixed")),
        tmp_path / "r.parquet",
        progress=False,
        traffic_agents="reactive",
    )
    assert replay.column("PDMS_v1").to_pylist() == reactive.column("PDMS_v1").to_pylist()  # v1 replays logs
    monkeypatch.delenv("NUPLAN_MAPS_ROOT", raising=False)
    with pytest.raises(ValueError, match="traffic_agents='reactive' on NAVSIM metric caches.*NUPLAN_MAPS_ROOT"):
        evaluate(
            "constant_velocity",
            str(METRIC_CACHES / "v2"),
            tmp_path / "c.parquet",
            progress=False,
            two_stage=False,
            traffic_agents="reactive",
        )


def test_a_cache_scene_without_its_current_frame_is_refused_for_reactive_traffic():
    from dataclasses import replace

    cache = cache_of("p13_straight_adjacent")
    old = replace(cache.scene, scoring_inputs=replace(cache.scene.scoring_inputs, agent_now=None))
    _, plans, _ = candidates("p13_straight_adjacent")
    score(old, plans, "v2")  # log replay does not need it
    with pytest.raises(SceneError, match="without its current frame"):
        score(ScoringCache(old, agent_lanes=cache.agent_lanes), plans, "v2", traffic_agents="reactive")
