"""One hand-made scene per rule of NAVSIM's PDM score (`pdm_planner/scoring` upstream), answers known by
construction."""

from __future__ import annotations

import numpy as np

from navplan.scoring.scorer import score
from tests.scenes import straight_plan, straight_road


def test_empty_road_at_speed_is_perfect():
    s = score(straight_road(), straight_plan(10.0), "v1")
    assert (s.NC[0], s.DAC[0], s.DDC[0], s.TTC[0], s.C[0]) == (1, 1, 1, 1, 1)
    assert s.PDMS[0] > 0.9


def test_front_collision_with_stopped_vehicle_is_at_fault():
    s = score(straight_road([("vehicle", 25.0, 0.0, 0.0, 0.0, 0.0)]), straight_plan(10.0), "v1")
    assert s.NC[0] == 0.0 and s.TTC[0] == 0.0 and s.PDMS[0] == 0.0


def test_static_object_collision_scores_half():
    s = score(straight_road([("traffic_cone", 25.0, 0.0, 0.0, 0.0, 0.0)]), straight_plan(10.0), "v1")
    assert s.NC[0] == 0.5


def test_rear_end_by_other_is_not_at_fault():
    scene = straight_road([("vehicle", -9.0, 0.0, 0.0, 20.0, 0.0)])
    s = score(scene, straight_plan(10.0), "v1")
    assert s.NC[0] == 1.0


def test_collision_while_ego_stands_still_is_not_at_fault():
    scene = straight_road([("vehicle", 2.0, -6.0, np.pi / 2, 0.0, 4.0)], speed=0.0)
    s = score(scene, np.zeros((8, 3)), "v1")
    assert s.NC[0] == 1.0


def test_lateral_contact_is_at_fault_only_across_lanes():
    side = ("vehicle", 1.5, 4.0, 0.0, 10.0, -1.2)  # drifts from the left lane into the ego's side
    in_lane = score(straight_road([side]), straight_plan(10.0), "v1")
    late = ("vehicle", 1.5, 5.5, 0.0, 10.0, -0.6)  # meets the ego only once it straddles the lanes
    straddling = score(straight_road([late]), straight_plan(10.0, lateral=1.75), "v1")
    assert in_lane.NC[0] == 1.0
    assert straddling.NC[0] == 0.0


def test_leaving_the_road_fails_drivable_area():
    s = score(straight_road(), straight_plan(10.0, lateral=-6.0), "v1")
    assert s.DAC[0] == 0.0 and s.PDMS[0] == 0.0


def test_driving_in_the_oncoming_lane_fails_driving_direction():
    s = score(straight_road(), straight_plan(10.0, lateral=7.0), "v1")
    assert s.DDC[0] == 0.0 and s.DAC[0] == 1.0


def test_harsh_brake_is_uncomfortable():
    t = (np.arange(8) + 1) * 0.5
    x = np.minimum(10.0 * t - 4.5 * t**2, 10.0**2 / 9.0)
    s = score(straight_road(), np.column_stack([x, np.zeros(8), np.zeros(8)]), "v1")
    assert s.C[0] == 0.0


def test_progress_is_relative_to_pdm_closed():
    slow, fast = score(straight_road(), np.stack([straight_plan(4.0), straight_plan(15.0)]), "v1").EP
    assert 0.0 < slow < 0.6
    assert fast == 1.0


def test_ttc_sees_a_stopped_vehicle_before_contact():
    s = score(straight_road([("vehicle", 48.0, 0.0, 0.0, 0.0, 0.0)]), straight_plan(10.0), "v1")
    assert s.NC[0] == 1.0 and s.TTC[0] == 0.0


def test_lane_keeping_20_step_rule():
    far = score(straight_road(), straight_plan(10.0, lateral=1.0, ramp=False), "v2")
    near = score(straight_road(), straight_plan(10.0, lateral=0.3, ramp=False), "v2")
    assert far.LK[0] == 0.0 and near.LK[0] == 1.0


def test_lane_keeping_skips_intersection_steps():
    # the box centre is inside the intersection from x = 12 to 30 m: the off-centre run is broken up
    scene = straight_road(intersection=(12.0, 30.0, -1.75, 5.25))
    s = score(scene, straight_plan(10.0, lateral=1.0, ramp=False), "v2")
    assert s.LK[0] == 1.0


def test_history_comfort_sees_the_junction():
    scene = straight_road()
    smooth = score(scene, straight_plan(10.0), "v2")
    stop = np.zeros((8, 3))  # from 10 m/s to a stand-still: the history says 10 m/s cruising
    stop[:, 0] = np.minimum(10 * (np.arange(8) + 1) * 0.5 - 2.0 * ((np.arange(8) + 1) * 0.5) ** 2, 12.0)
    harsh = score(scene, stop, "v2")
    assert smooth.HC[0] == 1.0 and harsh.HC[0] == 0.0


def test_extended_comfort_compares_overlapping_plans():
    scene = straight_road()
    same = score(scene, straight_plan(10.0), "v2", previous_plans=straight_plan(10.0))
    t = (np.arange(8) + 1) * 0.5
    swerve = np.column_stack([10.0 * t, 1.5 * np.sin(t * 2.0), 1.5 * 2.0 * np.cos(t * 2.0) / 10.0])
    changed = score(scene, swerve, "v2", previous_plans=straight_plan(10.0))
    assert same.EC[0] == 1.0 and changed.EC[0] == 0.0
    assert abs(same.EPDMS[0] - score(scene, straight_plan(10.0), "v2").EPDMS[0]) < 0.2


def test_human_filter_sets_metrics_the_human_fails_to_one():
    human_offroad = straight_plan(10.0, lateral=-6.0)
    scene = straight_road(human=human_offroad)
    s = score(scene, straight_plan(10.0, lateral=-6.0), "v2")
    unfiltered = score(scene, straight_plan(10.0, lateral=-6.0), "v2", human_filter=False)
    assert unfiltered.DAC[0] == 0.0 and s.DAC[0] == 1.0 and s.EPDMS[0] > 0.0


def test_human_filter_ignores_half_scores():
    cone = ("traffic_cone", 25.0, 0.0, 0.0, 0.0, 0.0)
    scene = straight_road([cone], human=straight_plan(10.0))
    assert score(scene, straight_plan(10.0), "v2", human_filter=False).NC[0] == 0.5
    scene = straight_road([cone], human=straight_plan(10.0))
    s = score(scene, straight_plan(10.0), "v2")
    assert s.NC[0] == 0.5
