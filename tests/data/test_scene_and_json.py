"""Scene validation, JSON round trips, and the `navplan score` command."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from navplan.data.json_scene import JsonSceneError, json_scene_to_dict, load_json_scene
from navplan.data.scene import SceneError
from navplan.evaluation.cli.main import main
from tests.conftest import vector_files
from tests.scenes import straight_road


def test_validate_names_the_bad_field():
    scene = straight_road([("vehicle", 20.0, 0.0, 0.0, 0.0, 0.0)])
    poses = scene.agent_poses.copy()
    poses[0, 3, 0] = np.nan
    with pytest.raises(SceneError, match="agent_poses.*NaN"):
        replace(scene, agent_poses=poses).validate()
    with pytest.raises(SceneError, match="ego_states.*shape"):
        replace(scene, ego_states=scene.ego_states[:, :5]).validate()
    with pytest.raises(SceneError, match="ego_times.*increasing"):
        replace(scene, ego_times=np.array([-1.0, -1.5, -0.5, 0.0])).validate()
    with pytest.raises(SceneError, match="agent_categories.*unknown"):
        replace(scene, agent_categories=np.array([42])).validate()
    with pytest.raises(SceneError, match="route_roadblock_ids"):
        replace(scene, route_roadblock_ids=("nowhere",)).validate()


@pytest.mark.parametrize("path", vector_files()[:6] + vector_files()[-2:], ids=lambda p: p.stem)
def test_json_round_trip_is_exact(path):
    assert json_scene_to_dict(load_json_scene(path)) == json.loads(path.read_text())


def test_agent_history_survives_json_version_2_and_the_store(tmp_path):
    """A synthetic scene's 2 s of agent history is written as navsim_ref_scene/2 (states before now)
    and read back exactly; the store keeps it too; a scene without history stays version 1."""
    from navplan.data.json_scene import JsonScene, parse_json_scene
    from navplan.data.synthetic import generate_scene
    from navplan.sources.store import load_store, scenes_equal, write_store

    scene = generate_scene("synthetic-mini", 3)
    assert scene.history_frames == 4 and scene.num_agents
    data = json_scene_to_dict(JsonScene(scene, ()))
    assert data["format"] == "navsim_ref_scene/2" and data["agents"][0]["states"][0]["t"] == -2.0
    back = parse_json_scene(data).scene
    for name in ("agent_history_poses", "agent_history_velocities", "agent_history_valid", "agent_poses"):
        assert np.array_equal(getattr(back, name), getattr(scene, name)), name
    assert scenes_equal(load_store(write_store([scene], tmp_path / "s.npz")), [scene])
    data["agents"][0]["states"][0]["t"] = -2.5
    with pytest.raises(JsonSceneError, match=r"agents\[0\]\.states\[0\]\.t': expected `float` >= -2.0, got -2.5"):
        parse_json_scene(data)
    data["format"], data["agents"][0]["states"][0]["t"] = "navsim_ref_scene/1", -2.0  # version 1 has no history
    with pytest.raises(JsonSceneError, match=r"agents\[0\]\.states\[0\]\.t': must lie in \[0, 10.0\] s"):
        parse_json_scene(data)
    assert json.loads(vector_files()[0].read_text())["format"] == "navsim_ref_scene/1"  # version 1 still reads


def test_a_store_of_another_split_version_is_refused_by_name(tmp_path):
    from navplan.data.synthetic import SPLIT_VERSION, SplitVersionError
    from navplan.sources.catalog import open_source
    from navplan.sources.store import write_store
    from tests.frozen.synthetic_v1 import generate_scene as generate_v1

    old = {"kind": "synthetic", "split": "synthetic-mini", "split_version": SPLIT_VERSION - 1, "scenes": 2}
    path = write_store(
        [generate_v1("synthetic-mini", i) for i in range(2)],
        tmp_path / "old.npz",
        metadata={"fingerprint": {"scenes": old}},
    )
    with pytest.raises(
        SplitVersionError, match=rf"old\.npz: built from synthetic-mini of synthetic split version {SPLIT_VERSION - 1}"
    ):
        open_source(str(path))


def test_bad_file_error_names_file_and_key(tmp_path):
    data = json.loads(vector_files()[0].read_text())
    del data["ego"]["vx"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(JsonSceneError, match=r"bad\.json.*ego\.vx"):
        load_json_scene(bad)
    truncated = tmp_path / "truncated.json"
    truncated.write_text(vector_files()[0].read_text()[:500])
    with pytest.raises(JsonSceneError, match="truncated.json.*not valid JSON"):
        load_json_scene(truncated)


def test_score_command_scores_good_files_and_fails_on_bad_ones(tmp_path, capsys):
    bad = tmp_path / "broken.json"
    bad.write_text("{}")
    good = vector_files()[0]
    code = main(["score", "--json", "--version", "v1", str(bad), str(good)])
    out, err = capsys.readouterr()
    assert code == 1
    assert "broken.json" in err and "format" in err
    result = json.loads(out.strip().splitlines()[-1])
    official = json.loads(good.with_name(good.name.replace(".json", ".official.json")).read_text())
    assert [c["name"] for c in result["v1"]["candidates"]] == [c["name"] for c in official["v1"]["candidates"]]
    assert result["v1"]["candidates"][0]["PDMS"] == pytest.approx(official["v1"]["candidates"][0]["PDMS"], abs=1e-6)


def test_a_store_built_by_build_store_for_another_split_version_is_refused(tmp_path, monkeypatch):
    """The guard reads the split version where `build-store` writes it (fingerprint.inputs.scenes)."""
    from navplan.data import scene_source
    from navplan.data.synthetic import SPLIT_VERSION, SplitVersionError
    from navplan.evaluation.build_store import build_store
    from navplan.sources import catalog
    from navplan.sources.store import store_metadata

    monkeypatch.setattr(scene_source, "SPLIT_VERSION", SPLIT_VERSION - 1)  # what an older navplan wrote
    path = build_store("synthetic-mini", tmp_path / "old.npz", limit=2, workers=1, progress=False)
    monkeypatch.undo()
    recorded = store_metadata(path)["fingerprint"]["inputs"]["scenes"]
    assert recorded["split_version"] == SPLIT_VERSION - 1
    with pytest.raises(SplitVersionError, match=f"split version {SPLIT_VERSION - 1}"):
        catalog.open_source(str(path))
    current = build_store("synthetic-mini", tmp_path / "new.npz", limit=2, workers=1, progress=False)
    assert len(catalog.open_source(str(current))) == 2
