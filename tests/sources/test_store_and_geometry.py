"""The scene store (round trip, corruption) and the compiled point-in-polygon test against GEOS."""

from __future__ import annotations

import time
import zipfile

import numpy as np
import pytest
import shapely

from navplan.data.synthetic import generate_scene
from navplan.scoring.cache import ScoringCache
from navplan.sources.store import (
    StoreError,
    load_store,
    scenes_equal,
    store_metadata,
    write_store,
)


def test_store_round_trips_scenes_exactly(tmp_path):
    scenes = [generate_scene("synthetic-mini", i) for i in range(6)]
    path = write_store(scenes, tmp_path / "mini.npz", metadata={"split": "synthetic-mini"})
    assert scenes_equal(load_store(path), scenes)
    assert store_metadata(path) == {"split": "synthetic-mini"}


def test_store_reports_corruption_and_missing_files(tmp_path):
    path = write_store([generate_scene("synthetic-mini", 0)], tmp_path / "one.npz")
    with pytest.raises(StoreError, match="no such"):
        load_store(tmp_path / "missing.npz")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(StoreError, match="bad.npz"):
        load_store(bad)
    tampered = tmp_path / "tampered.npz"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(tampered, "w") as dst:
        for item in src.infolist():
            payload = src.read(item.filename)
            if item.filename == "ego_states.npy":
                payload = payload[:-8] + np.float64(1.0).tobytes()
            dst.writestr(item, payload)
    with pytest.raises(StoreError, match="checksum"):
        load_store(tampered)


def test_compiled_point_in_polygon_agrees_with_geos_on_and_off_edges():
    rng = np.random.default_rng(0)
    for index in range(12):
        drivable = ScoringCache(generate_scene("synthetic-val", index)).drivable
        centre = drivable.bounds[:, :2].mean(axis=0)
        edges = (drivable.vertices[:-1] + drivable.vertices[1:]) / 2
        points = np.concatenate([centre + rng.uniform(-80, 80, (3000, 2)), drivable.vertices, edges])
        fast = drivable.points_in_polygons(points)
        slow = np.stack([shapely.contains_xy(p, points[:, 0], points[:, 1]) for p in drivable.polygons])
        np.testing.assert_array_equal(fast, slow)


def test_cli_build_store_and_render_write_their_files(tmp_path, capsys):
    from navplan.evaluation.cli.main import main

    store = tmp_path / "mini.npz"
    assert main(["build-store", "synthetic-mini", "--limit", "3", "--out", str(store)]) == 0
    png = tmp_path / "scene.png"
    assert (
        main(
            ["render", "--scenes", str(store), "--token", "synthetic-mini-00002", "--plan", "human", "--out", str(png)]
        )
        == 0
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["render", "--scenes", str(store), "--token", "missing", "--out", str(png)]) == 2
    assert "unknown scene token 'missing'" in capsys.readouterr().err


def test_stored_scoring_caches_skip_pdm_closed_planning(tmp_path, monkeypatch):
    from navplan.evaluation.build_store import build_store
    from navplan.scoring import cache as cache_module
    from navplan.scoring.planning.baselines import constant_velocity_plan
    from navplan.scoring.scorer import score
    from navplan.sources.catalog import open_source

    path = build_store("synthetic-mini", tmp_path / "mini.npz", limit=4, workers=1, progress=False)
    fresh = [
        score(
            generate_scene("synthetic-mini", i), constant_velocity_plan(generate_scene("synthetic-mini", i))[None], "v2"
        )
        for i in range(4)
    ]

    def no_planning(*args, **kwargs):
        raise AssertionError("PDM-Closed planned although the store holds its poses")

    monkeypatch.setattr(cache_module, "make_proposals", no_planning)
    source = open_source(path)
    for i in range(4):
        stored = {k.removeprefix("pdm_closed_"): v for k, v in source.stored_cache(i).items()}
        scene = source.scene(i)
        result = score(ScoringCache(scene, stored), constant_velocity_plan(scene)[None], "v2")
        assert result.row(0) == pytest.approx(fresh[i].row(0), nan_ok=True)


def test_build_store_resumes_from_finished_parts(tmp_path, monkeypatch):
    from navplan.evaluation import build_store as module

    out = tmp_path / "val.npz"
    parts = out.with_name(out.name + ".parts")
    original, calls = module._build_part, []

    def killed_in_the_second_part(*args):
        if calls:
            raise KeyboardInterrupt
        calls.append(args[1])
        return original(*args)

    monkeypatch.setattr(module, "_build_part", killed_in_the_second_part)
    with pytest.raises(KeyboardInterrupt):
        module.build_store("synthetic-val", out, limit=80, workers=1, progress=False)
    (parts / "part-00001.npz").write_bytes(b"cut short by a kill")  # an interrupted part is redone
    calls.clear()
    monkeypatch.setattr(module, "_build_part", lambda *a: calls.append(a[1]) or original(*a))
    module.build_store("synthetic-val", out, limit=80, workers=1, progress=False)
    assert calls == [list(range(50, 80))]
    scenes = load_store(out)
    assert [s.token for s in scenes] == [f"synthetic-val-{i:05d}" for i in range(80)]
    assert not parts.exists()
    time.sleep(2.1)  # past the zip format's 2 s clock: a member stamped with the time of writing would differ
    uninterrupted = module.build_store(
        "synthetic-val", tmp_path / "uninterrupted.npz", limit=80, workers=1, progress=False
    )
    assert out.read_bytes() == uninterrupted.read_bytes()
