"""The Argoverse 2 reader on the real logs in tests/fixtures/argoverse2: windows equal the reference scenes
of tests/fixtures/vectors/av2 (converted by the same rules), and real traffic scores as it should."""

from __future__ import annotations

import json

import numpy as np
import pytest

from navplan.data.av2 import SensorLog
from navplan.data.av2_logs import load_av2_logs
from navplan.data.json_scene import load_json_scene
from navplan.scoring.planning.baselines import constant_velocity_plan, human_plan
from navplan.scoring.scorer import score
from tests.conftest import AV2_LOGS as LOGS
from tests.conftest import AV2_ROOT, VECTORS


@pytest.fixture(scope="module")
def logs() -> dict[str, SensorLog]:
    return {d.name[:8]: SensorLog(d) for d in sorted(LOGS.iterdir())}


def _reference_files():
    return sorted(f for f in (VECTORS / "av2").glob("av2_*.json") if not f.name.endswith(".official.json"))


@pytest.mark.parametrize("path", _reference_files(), ids=lambda p: p.stem)
def test_window_equals_the_reference_scene(path, logs):
    reference = load_json_scene(path).scene
    _, log8, frame = path.stem.split("_")
    scene = logs[log8].scene(int(frame[1:]))
    assert scene.token == path.stem
    assert scene.route_roadblock_ids == reference.route_roadblock_ids
    # float64 throughout; the reference files round to 1e-4 (half an ulp of the fourth decimal, plus the
    # real 0.2 % longer frame spacing in velocities): 2e-4; sizes and centrelines are written to 1e-3
    np.testing.assert_allclose(scene.ego_states, reference.ego_states, atol=2e-4)
    np.testing.assert_allclose(scene.previous_ego, reference.previous_ego, atol=2e-4)
    np.testing.assert_allclose(scene.human_future[:8], reference.human_future, atol=2e-4)
    mine = {track: i for i, track in enumerate(scene.agent_ids)}
    assert set(mine) == set(reference.agent_ids)
    for j, track in enumerate(reference.agent_ids):
        i = mine[track]
        assert scene.agent_categories[i] == reference.agent_categories[j]
        np.testing.assert_array_equal(scene.agent_valid[i], reference.agent_valid[j])
        ok = reference.agent_valid[j]
        np.testing.assert_allclose(scene.agent_poses[i, ok, :2], reference.agent_poses[j, ok, :2], atol=2e-4)
        np.testing.assert_allclose(
            np.cos(scene.agent_poses[i, ok, 2] - reference.agent_poses[j, ok, 2]), 1.0, atol=1e-9
        )
        np.testing.assert_allclose(scene.agent_velocities[i, ok], reference.agent_velocities[j, ok], atol=2e-4)
        np.testing.assert_allclose(scene.agent_sizes[i], reference.agent_sizes[j], atol=1e-3)
    assert [lane.id for lane in scene.map.lanes] == [lane.id for lane in reference.map.lanes]
    for a, b in zip(scene.map.lanes, reference.map.lanes, strict=False):
        np.testing.assert_allclose(a.centerline, b.centerline, atol=1e-3)
        assert set(a.outgoing) == set(b.outgoing) and a.connector == b.connector
    assert len(scene.map.intersections) == len(reference.map.intersections)


@pytest.mark.parametrize("path", _reference_files()[::4], ids=lambda p: p.stem)
def test_converted_window_scores_as_nasvims_official_code(path, logs):
    item = load_json_scene(path)
    official = json.loads(path.with_name(path.stem + ".official.json").read_text())
    _, log8, frame = path.stem.split("_")
    scene = logs[log8].scene(int(frame[1:]))
    plans = np.stack([c.poses for c in item.candidates])
    mine = score(scene, plans, "v1")
    for i, candidate in enumerate(official["v1"]["candidates"]):
        for name in ("NC", "DAC", "DDC", "TTC", "C"):
            assert getattr(mine, name)[i] == candidate[name], (candidate["name"], name)
        # EP differs by the real vs rounded timestamps (README)
        assert mine.PDMS[i] == pytest.approx(candidate["PDMS"], abs=5e-3)


def test_every_window_of_the_shared_logs_converts_and_the_human_drives_well():
    scenes = load_av2_logs(AV2_ROOT)
    assert len(scenes) >= 30
    human = [score(s, human_plan(s)[None, :8]) for s in scenes]
    const = [score(s, constant_velocity_plan(s)[None]) for s in scenes]
    clean = np.mean([h.NC[0] == 1 and h.DAC[0] == 1 for h in human])
    assert clean >= 0.95
    pdms_human, pdms_const = np.mean([h.PDMS[0] for h in human]), np.mean([c.PDMS[0] for c in const])
    assert pdms_human >= 0.85 and pdms_const < pdms_human


def test_annotations_with_ego_rows_give_the_same_windows(tmp_path, logs):
    import pyarrow as pa
    import pyarrow.feather as feather

    source = next(d for d in sorted(LOGS.iterdir()) if d.name.startswith("7fab2350"))
    log = tmp_path / source.name
    log.mkdir()
    for item in source.iterdir():
        if item.name != "annotations.feather":
            (log / item.name).symlink_to(item)
    table = feather.read_table(source / "annotations.feather")
    times = np.unique(table["timestamp_ns"].to_numpy())
    ego = {name: [] for name in table.column_names}
    for t in times:
        row = {
            "timestamp_ns": int(t),
            "track_uuid": "ego",
            "category": "EGO_VEHICLE",
            "length_m": 4.877,
            "width_m": 2.0,
            "height_m": 1.473,
            "qw": 1.0,
            "qx": 0.0,
            "qy": 0.0,
            "qz": 0.0,
            "tx_m": 0.0,
            "ty_m": 0.0,
            "tz_m": 0.0,
            "num_interior_pts": 0,
        }
        for name in table.column_names:
            ego[name].append(row[name])
    with_ego = pa.concat_tables([table, pa.table(ego, schema=table.schema)])
    feather.write_feather(with_ego, log / "annotations_with_ego.feather")
    converted = SensorLog(log).scene(5)
    reference = logs["7fab2350"].scene(5)
    assert converted.agent_ids == reference.agent_ids and "ego" not in converted.agent_ids
    np.testing.assert_array_equal(converted.agent_poses, reference.agent_poses)


def test_motion_forecasting_scenario_windows():
    from navplan.data.av2_scenario import load_scenario

    path = next((AV2_ROOT / "motion_forecasting").rglob("scenario_*.parquet"))
    scenes = load_scenario(path)
    assert len(scenes) == 9  # 22 frames at 2 Hz, windows of 14 every frame
    for scene in scenes:
        assert scene.num_agents > 10 and scene.route_roadblock_ids
        human = score(scene, scene.human_future[None, :8])
        assert human.NC[0] == 1 and human.DAC[0] == 1


def test_an_av2_folder_is_a_scene_source_for_the_env():
    import gymnasium as gym

    import navplan.envs  # noqa: F401

    env = gym.make("NavsimPlan-v0", config={"scenes": str(LOGS)})
    _, info = env.reset(options={"scene_token": "av2_7fab2350_j05"})
    assert info["log_name"].startswith("7fab2350")


def test_av2_errors_name_the_file(tmp_path):
    from navplan.data.av2 import Av2Error

    with pytest.raises(Av2Error, match="no such AV2 log folder"):
        SensorLog(tmp_path / "missing")
    (tmp_path / "log").mkdir()
    (tmp_path / "log" / "annotations.feather").write_bytes(b"garbage")
    with pytest.raises(Av2Error, match="annotations.feather"):
        SensorLog(tmp_path / "log")


def test_evaluate_command_prints_json_for_human_and_constant_velocity(capsys):
    from navplan.evaluation.cli.main import main

    results = {}
    for policy in ("human", "constant_velocity"):
        assert main(["evaluate", "--scenes", str(AV2_ROOT), "--policy", policy, "--json"]) == 0
        results[policy] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for result in results.values():
        assert {"PDMS", "NC", "DAC", "DDC", "EP", "TTC", "C", "EPDMS", "TLC", "LK", "HC"} <= set(result)
        assert all(0.0 <= result[k] <= 1.0 for k in ("PDMS", "NC", "DAC", "EP", "EPDMS"))
    assert results["human"]["PDMS"] >= 0.85
    assert results["constant_velocity"]["PDMS"] < results["human"]["PDMS"]
