"""The shipped HighwayPlan-v0 scenes: what highway-env generates, with the PDM-Closed plans the
scorer makes, and a damaged file is refused by name and falls back to generating."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from navplan.data.highway import generate_highway_scene
from navplan.scoring.cache import ScoringCache
from navplan.sources import highway
from navplan.sources.highway import SHIPPED_SET, HighwayScenes
from navplan.sources.highway_set import HighwaySetError, ShippedHighwaySet
from navplan.sources.store import scenes_equal


def test_shipped_scenes_are_the_generated_ones_with_their_pdm_closed_plans():
    shipped = ShippedHighwaySet(SHIPPED_SET)
    assert len(shipped) == 1000 and shipped.header["lanes"] == 3 and shipped.header["vehicles"] == 20
    for episode in (0, 7, 999):
        generated = generate_highway_scene(episode)
        assert scenes_equal([shipped.scene(episode)], [generated])
    cache = shipped.stored_cache(7)
    for version in ("v1", "v2"):
        planned = ScoringCache(generate_highway_scene(7)).pdm_closed_poses(version)
        np.testing.assert_array_equal(cache[f"pdm_closed_{version}"], planned)


def test_highway_scenes_come_from_the_shipped_set_up_to_its_end_then_are_made(tmp_path, monkeypatch):
    monkeypatch.setenv("NAVPLAN_CACHE_DIR", str(tmp_path))
    source = HighwayScenes(1001)
    assert source.stored_cache(3) and source.scene(3).token == "highway-000003"
    assert not list(tmp_path.rglob("*.npz"))  # nothing generated for a shipped scene
    assert source.stored_cache(1000) == {} and source.scene(1000).token == "highway-001000"
    assert len(list(tmp_path.rglob("*.npz"))) == 1


def test_a_damaged_shipped_set_is_refused_by_name_and_scenes_are_made_instead(tmp_path, monkeypatch):
    damaged = tmp_path / "highway-1000.npz"
    with zipfile.ZipFile(SHIPPED_SET) as src, zipfile.ZipFile(damaged, "w") as dst:
        for item in src.infolist():
            payload = src.read(item.filename)
            if item.filename == "x0.npy":
                payload = payload[:-8] + np.float64(1.0).tobytes()
            dst.writestr(item, payload)
    with pytest.raises(HighwaySetError, match="highway-1000.npz.*x0.*checksum"):
        ShippedHighwaySet(damaged)
    monkeypatch.setattr(highway, "SHIPPED_SET", damaged)
    highway.shipped_scenes.cache_clear()
    monkeypatch.setenv("NAVPLAN_CACHE_DIR", str(tmp_path / "cache"))
    try:
        with pytest.warns(UserWarning, match="ignoring the shipped highway scenes"):
            scene = HighwayScenes(10).scene(2)
        assert scenes_equal([scene], [generate_highway_scene(2)])
    finally:
        highway.shipped_scenes.cache_clear()


def test_a_corrupt_cache_file_of_a_made_scene_is_made_again(tmp_path, monkeypatch):
    monkeypatch.setenv("NAVPLAN_CACHE_DIR", str(tmp_path))
    source = HighwayScenes(1001)
    made = source.scene(1000)
    (path,) = tmp_path.rglob("001000.npz")
    path.write_bytes(b"not a store")
    with pytest.warns(UserWarning, match="remaking highway scene 1000"):
        again = HighwayScenes(1001).scene(1000)
    assert scenes_equal([again], [made])
