"""The NAVSIM reader on fixtures written by the tests in the real formats (OpenScene log pickle,
nuPlan GeoPackage): every field, route, centreline and drivable map; errors; unsafe pickles."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from navplan.data.navsim import (
    NavsimLog,
    NavsimLogError,
    SceneFilter,
    _agents,
    load_navsim_scenes,
    read_log,
)
from navplan.data.nuplan_map import NuPlanMapError
from navplan.data.scene_source import UnknownSceneError
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score
from tests.nuplan_fixtures import (
    ORIGIN,
    fixture_frames,
    fixture_world,
    write_log,
    write_map_root,
)

pytest.importorskip("pyogrio", reason="pyogrio reads the nuPlan GeoPackage maps")
EVERY_FRAME = SceneFilter(frame_interval=1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("navsim")
    maps = write_map_root(root / "maps", fixture_world())
    log = write_log(
        root / "openscene" / "navsim_logs" / "test" / "2021.05.12.22.00.38_veh-35_01008_01518.pkl", fixture_frames()
    )
    return {"root": root, "maps": maps, "data": root / "openscene", "log": log}


def test_every_field_reads_back(data):
    scenes = load_navsim_scenes(data["data"], data["maps"], scene_filter=EVERY_FRAME)
    assert [s.token for s in scenes] == ["tok0004abcdef04", "tok0005abcdef05"]  # frame 3 has no route
    scene = scenes[0]
    frames = fixture_frames()
    assert scene.source == "navsim" and scene.map_name == "us-nv-las-vegas-strip"
    assert scene.log_name == frames[4]["log_name"] and scene.timestamp_us == frames[4]["timestamp"]
    np.testing.assert_allclose(scene.ego_states[:, 0], ORIGIN[0] + 5.0 + 8.0 * 0.5 * np.arange(1, 5))
    np.testing.assert_allclose(scene.ego_states[:, 3], 8.0)
    np.testing.assert_allclose(scene.human_future[:, 0], 4.0 * np.arange(1, 11), atol=1e-9)
    assert scene.previous_token == "tok0003abcdef03" and scene.driving_command == 1
    np.testing.assert_allclose(scene.previous_ego, scene.ego_states[-2])
    lead = scene.agent_ids.index("track_lead")
    np.testing.assert_allclose(scene.agent_poses[lead, :, 0], ORIGIN[0] + 25.0 + 6.0 * (2.0 + 0.5 * np.arange(11)))
    np.testing.assert_allclose(scene.agent_velocities[lead, :, 0], 6.0)
    np.testing.assert_allclose(scene.agent_sizes[lead], [4.6, 1.9, 1.6])
    cone = scene.agent_ids.index("track_cone")
    assert scene.agent_categories[cone] == 3 and np.all(scene.agent_velocities[cone] == 0)
    assert scene.traffic_light_ids == ("31",)
    assert scene.traffic_light_red[0].tolist() == [False, False] + [True] * 9  # red from frame 6 on
    assert scene.camera_paths == (f"{frames[4]['log_name']}/CAM_F0/0004.jpg",) and scene.lidar_path.endswith("0004.pcd")
    assert scene.route_roadblock_ids == ("1", "3", "2")
    lanes = scene.map.lane_by_id()
    assert set(lanes) == {"11", "12", "21", "22", "31", "32"}
    assert lanes["31"].incoming == ("11",) and lanes["31"].outgoing == ("21",) and lanes["31"].connector
    assert lanes["11"].outgoing == ("31",) and lanes["21"].incoming == ("31",)
    np.testing.assert_allclose(lanes["11"].centerline[:, 0], ORIGIN[0] + np.linspace(0, 100, 11))
    blocks = scene.map.roadblock_by_id()
    assert blocks["1"].lanes == ("11", "12") and blocks["1"].outgoing == ("3",) and blocks["3"].incoming == ("1",)
    assert [a.id for a in scene.map.intersections] == ["40"] and [a.id for a in scene.map.carpark_areas] == ["50"]
    cache = ScoringCache(scene)
    assert cache.route_roadblock_ids == ("1", "3", "2")
    assert cache.starting_lane == "11"
    assert cache.centerline.length == pytest.approx(220.0)  # lane 11 (100 m) + connector 31 (20 m) + lane 21 (100 m)
    assert set(cache.drivable.tokens) == {"1", "2", "11", "12", "21", "22", "31", "32", "40", "50"}
    human = score(scene, scene.human_future[None, :8], "v2")
    assert human.NC[0] == 1 and human.DAC[0] == 1 and human.TLC[0] == 1


def test_non_overlapping_windows_and_filters(data):
    assert load_navsim_scenes(data["data"], data["maps"]) == []  # the one window's frame has no route
    kept = load_navsim_scenes(data["data"], data["maps"], scene_filter=SceneFilter(frame_interval=1, has_route=False))
    assert [s.token for s in kept] == ["tok0003abcdef03", "tok0004abcdef04", "tok0005abcdef05"]
    one = load_navsim_scenes(
        data["data"], data["maps"], scene_filter=SceneFilter(frame_interval=1, tokens=["tok0005abcdef05"])
    )
    assert [s.token for s in one] == ["tok0005abcdef05"]
    with pytest.raises(UnknownSceneError, match="no-such-token"):
        load_navsim_scenes(
            data["data"], data["maps"], scene_filter=SceneFilter(frame_interval=1, tokens=["no-such-token"])
        )


def test_boxes_rotate_with_the_ego_heading():
    frame = fixture_frames(count=1)[0]
    frame["ego2global_rotation"] = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # yaw = +90 deg
    frame["ego2global_translation"] = np.array([100.0, 200.0, 0.0])
    frame["anns"]["gt_boxes"] = np.array([[10.0, 2.0, 0.0, 4.0, 2.0, 1.5, 0.1]])
    frame["anns"]["gt_velocity_3d"] = np.array([[5.0, 0.0, 0.0]])
    for key in ("gt_names", "instance_tokens", "track_tokens"):
        frame["anns"][key] = frame["anns"][key][:1]
    agents = _agents([frame], "test")
    np.testing.assert_allclose(agents["agent_poses"][0, 0], [98.0, 210.0, np.pi / 2 + 0.1])
    np.testing.assert_allclose(agents["agent_velocities"][0, 0], [0.0, 5.0], atol=1e-12)


def test_corrupt_truncated_and_missing_files_name_themselves(data, tmp_path):
    truncated = tmp_path / "truncated.pkl"
    truncated.write_bytes(data["log"].read_bytes()[:500])
    with pytest.raises(NavsimLogError, match="truncated.pkl"):
        read_log(truncated)
    garbage = tmp_path / "garbage.pkl"
    garbage.write_bytes(b"not a pickle at all")
    with pytest.raises(NavsimLogError, match="garbage.pkl"):
        read_log(garbage)
    with pytest.raises(NavsimLogError, match="missing.pkl"):
        read_log(tmp_path / "missing.pkl")
    maps = write_map_root(tmp_path / "maps", fixture_world())
    gpkg = maps / "us-nv-las-vegas-strip" / "9.15.1915" / "map.gpkg"
    gpkg.unlink()
    with pytest.raises(NavsimLogError, match="map.gpkg"):
        NavsimLog(data["log"], maps).scenes(EVERY_FRAME)
    gpkg.write_bytes(b"SQLite format 3\x00 truncated")
    with pytest.raises((NavsimLogError, NuPlanMapError), match="map.gpkg"):
        NavsimLog(data["log"], maps).scenes(EVERY_FRAME)


class _Exploit:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.target}",))


def test_a_pickle_that_would_run_code_is_refused_and_nothing_runs(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps([{"token": "x", "payload": _Exploit(marker)}]))
    with pytest.raises(NavsimLogError, match="posix.system|os.system|not allowed"):
        read_log(path)
    assert not marker.exists()


def test_scenes_from_a_store_need_no_map(data, tmp_path, monkeypatch):
    from navplan.data import nuplan_map
    from navplan.sources.store import load_store, write_store

    scenes = load_navsim_scenes(data["data"], data["maps"], scene_filter=EVERY_FRAME)
    path = write_store(scenes, tmp_path / "navsim.npz")

    def no_map_queries(*args, **kwargs):
        raise AssertionError("a map query while loading from the store")

    monkeypatch.setattr(nuplan_map.NuPlanMap, "__init__", no_map_queries)
    monkeypatch.setattr(nuplan_map.NuPlanMap, "scene_map", no_map_queries)
    nuplan_map.open_map.cache_clear()
    loaded = load_store(path)
    result = score(loaded[0], loaded[0].human_future[None, :8])
    assert result.NC[0] == 1.0
