"""PDM-Closed against another forecast of the agents: constant acceleration from the agents' last history
keyframe, held until they stop; NAVSIM's constant velocity stays the EP normaliser."""

from __future__ import annotations

import numpy as np
import pytest

from navplan.data.synthetic import generate_scene
from navplan.scoring.cache import ScoringCache
from navplan.scoring.pdm_observation import history_accelerations, planner_observation
from navplan.scoring.planning.baselines import pdm_closed_plan

SCENES = [generate_scene("synthetic-val", i) for i in range(12)]


def test_history_accelerations_are_the_speed_change_over_the_last_keyframe():
    scene = next(s for s in SCENES if len(s.agent_ids) and np.abs(history_accelerations(s)).max() > 0.2)
    a = history_accelerations(scene)
    dt = -scene.agent_history_times[-1]
    i = int(np.argmax(np.abs(a)))
    then, now = np.hypot(*scene.agent_history_velocities[i, -1]), np.hypot(*scene.agent_velocities[i, 0])
    assert a[i] == pytest.approx((now - then) / dt)


def test_a_braking_agent_is_forecast_to_stop_and_a_steady_one_as_at_constant_velocity():
    scene = next(s for s in SCENES if len(s.agent_ids) and history_accelerations(s).min() < -0.5)
    cache = ScoringCache(scene)
    steady = planner_observation(scene, cache.ego, [], forecast="constant_velocity").objects
    braking = planner_observation(scene, cache.ego, [], forecast="constant_acceleration").objects
    assert steady.track_ids == braking.track_ids
    a = history_accelerations(scene)[[scene.agent_ids.index(t) for t in braking.track_ids]]
    speeds = np.hypot(*braking.velocities[:, 0].T)
    for row in np.flatnonzero(braking.is_agent & (speeds > 0.5)):
        travelled = np.hypot(*(braking.centers[row, -1] - braking.centers[row, 0]))
        held = np.hypot(*(steady.centers[row, -1] - steady.centers[row, 0]))
        if a[row] < -0.5:
            t = 5.0  # the forecast's last sample (index 50 held for two steps)
            stop = speeds[row] / -a[row]
            moved = min(t, stop)
            assert travelled == pytest.approx(speeds[row] * moved + 0.5 * a[row] * moved**2, rel=1e-9)
            assert travelled < held
        elif a[row] == 0.0:
            assert travelled == pytest.approx(held)


def test_pdm_closed_plans_anew_against_the_other_forecast_and_keeps_its_own_as_ep_normaliser():
    changed = 0
    for scene in SCENES:
        cache = ScoringCache(scene)
        before = pdm_closed_plan(cache)
        other = pdm_closed_plan(cache, forecast="constant_acceleration")
        assert np.array_equal(pdm_closed_plan(cache), before)  # the reference is untouched
        changed += not np.allclose(other, before)
    assert changed > 0
    with pytest.raises(ValueError, match="forecast must be one of"):
        pdm_closed_plan(ScoringCache(SCENES[0]), forecast="oracle")
