"""Known-answer tests: every sub-score NAVSIM's own code gave every candidate in tests/fixtures/vectors/."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from navplan.data.json_scene import load_json_scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score
from tests.conftest import vector_files

FILES = vector_files()
assert FILES, "no reference vectors found"
_CACHES: dict = {}


def _scored(path):
    if path not in _CACHES:
        item = load_json_scene(path)
        cache = ScoringCache(item.scene)
        plans = np.stack([c.poses for c in item.candidates])
        previous = None
        if item.scene.previous_ego is not None and all(c.previous_poses is not None for c in item.candidates):
            previous = np.stack([c.previous_poses for c in item.candidates])
        official = json.loads(path.with_name(path.name.replace(".json", ".official.json")).read_text())
        _CACHES[path] = (cache, score(cache, plans, "v1"), score(cache, plans, "v2", previous_plans=previous), official)
    return _CACHES[path]


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_v1_subscores_match_navsim(path):
    _, v1, _, official = _scored(path)
    for i, expected in enumerate(official["v1"]["candidates"]):
        for name in ("NC", "DAC", "DDC", "TTC", "C"):
            assert getattr(v1, name)[i] == expected[name], f"{expected['name']} {name}"
        for name in ("EP", "PDMS"):
            assert abs(getattr(v1, name)[i] - expected[name]) <= 1e-6, f"{expected['name']} {name}"


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_v2_subscores_match_navsim(path):
    _, _, v2, official = _scored(path)
    for i, expected in enumerate(official["v2"]["candidates"]):
        for name in ("NC", "DAC", "DDC", "TLC", "TTC", "LK", "HC", "EC"):
            want = expected[name]
            got = getattr(v2, name)[i]
            if want is None:
                assert math.isnan(got), f"{expected['name']} {name}: expected no EC"
            else:
                assert got == want, f"{expected['name']} {name}"
        assert abs(v2.EP[i] - expected["EP"]) <= 1e-6, f"{expected['name']} EP"
        assert abs(v2.EPDMS[i] - expected["EPDMS_one_stage"]) <= 1e-6, f"{expected['name']} EPDMS"


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_route_centerline_and_pdm_closed_match_navsim(path):
    cache, v1, _, official = _scored(path)
    for version in ("v1", "v2"):
        block = official[version]
        assert sorted(cache.route_lane_ids) == sorted(block["route_lane_ids"])
        assert abs(cache.centerline.length - block["centerline_length_m"]) < 1e-6
        poses = cache.pdm_closed(version).poses[::5][:9]
        assert np.abs(poses - np.array(block["pdm_closed"]["rear_axle_xyh_every_0p5s"])).max() < 1e-5
    for i, expected in enumerate(official["v1"]["candidates"]):
        simulated = np.array(expected["debug"]["simulated_candidate_x_y_heading_vx_every_0p1s"])
        assert np.abs(v1.states[i][:, [0, 1, 2, 3]] - simulated).max() < 1e-5
