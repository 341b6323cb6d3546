"""Rebuilding the shipped highway scenes: the rebuild source makes every scene anew."""

from __future__ import annotations

import pytest

from navplan.data.highway import generate_highway_scene
from navplan.sources import highway
from navplan.sources.store import scenes_equal


def test_the_rebuild_source_makes_its_scenes_anew(tmp_path, monkeypatch):
    from experiments.build_highway_set import fresh_scenes

    monkeypatch.setenv("NAVPLAN_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(highway, "shipped_scenes", lambda *a: pytest.fail("a fresh source read the shipped set"))
    source = fresh_scenes()
    assert len(source) == 1000 and source.stored_cache(3) == {}
    assert scenes_equal([source.scene(3)], [generate_highway_scene(3)])
    assert not list(tmp_path.rglob("*.npz"))  # nor the disk cache
