"""Each compiled scorer stage against the numpy / shapely code it replaced (`replaced_scorer_code`),
on inputs that reach its edge cases: equal where the old code's arithmetic is replayed, within
rounding where the algorithm changed (the tridiagonal curvature fit)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely

from navplan.data.constants import SIM_STEPS, TTC_FUTURE_STEPS
from navplan.data.geometry import ego_boxes, ego_corners
from navplan.data.synthetic import generate_scene
from navplan.scoring import comfort, driving_direction, lane_keeping, traffic_lights
from navplan.scoring.box_intersection import box_circles
from navplan.scoring.cache import ScoringCache
from navplan.scoring.collisions import no_at_fault_collisions
from navplan.scoring.drivable_map import DrivableMap
from navplan.scoring.polyline import distance_to_points, project_points, segment_runs, segment_starts
from navplan.scoring.route import Centerline
from navplan.scoring.simulation.profile_fit import fit_profiles
from navplan.scoring.simulation.reference import interpolate_poses, plan_knot_times_us, query_times_us
from navplan.scoring.simulation.rollout import simulate_plans
from navplan.scoring.ttc import time_to_collision
from tests.frozen import replaced_scorer_code as old
from tests.frozen.scorer_frozen import frozen_plans


def _rollouts(count: int = 24, split: str = "synthetic-val"):
    """(cache, states [64, 41, 11]) of frozen plans on the first scenes of a split."""
    for index in range(count):
        cache = ScoringCache(generate_scene(split, index))
        yield cache, simulate_plans(frozen_plans(cache.scene, index), cache.ego, cache.scene.timestamp_us)


def _translated(drivable: DrivableMap, offset: np.ndarray) -> DrivableMap:
    """The same map moved by `offset` (e.g. to UTM coordinates), rebuilt as `build_drivable_map` does."""
    polygons = shapely.transform(drivable.polygons, lambda xy: xy + offset)
    shapely.prepare(polygons)
    rings = [shapely.get_coordinates(p.exterior) for p in polygons]
    return DrivableMap(
        drivable.tokens,
        drivable.layers,
        polygons,
        np.ascontiguousarray(shapely.bounds(polygons)),
        np.ascontiguousarray(np.concatenate(rings)),
        np.cumsum([0] + [len(r) for r in rings]).astype(np.int64),
    )


@pytest.mark.parametrize("offset", [(0.0, 0.0), (664_000.0, 3_997_000.0)], ids=["local", "utm"])
def test_point_in_polygon_agrees_with_geos_on_1e5_points_with_vertices_and_edges(offset):
    rng = np.random.default_rng(0)
    total = 0
    for index in range(12):
        drivable = _translated(ScoringCache(generate_scene("synthetic-val", index)).drivable, np.array(offset))
        v = drivable.vertices
        along = v[:-1] + rng.uniform(0, 1, (len(v) - 1, 1)) * (v[1:] - v[:-1])  # on (or a rounding off) edges
        nudged = along + rng.choice([-1e-9, 0.0, 1e-9], (len(along), 2))
        centre = drivable.bounds[:, :2].mean(axis=0)
        points = np.concatenate([centre + rng.uniform(-90, 90, (6000, 2)), v, (v[:-1] + v[1:]) / 2, along, nudged])
        for batch in (points, points[:246]):  # one plan's worth too: other buckets, other culled runs
            fast = drivable.points_in_polygons(batch)
            slow = np.stack([shapely.contains_xy(p, batch[:, 0], batch[:, 1]) for p in drivable.polygons])
            np.testing.assert_array_equal(fast, slow)
        total += len(points)
    assert total >= 100_000


def test_polyline_projection_and_distance_are_geos_bit_for_bit():
    rng = np.random.default_rng(1)
    for trial in range(120):
        vertices = np.cumsum(rng.normal(0, [3, 1], (int(rng.integers(2, 60)), 2)), axis=0)
        if trial % 3 == 0:
            vertices = np.round(vertices)  # integer grid: equidistant segments, ties between them
        line = shapely.LineString(vertices)
        points = np.concatenate(
            [rng.normal(vertices.mean(0), 20, (200, 2)), vertices, (vertices[1:] + vertices[:-1]) / 2]
        )
        if trial % 3 == 0:
            points = np.concatenate([points, np.round(rng.normal(vertices.mean(0), 10, (100, 2)))])
        np.testing.assert_array_equal(
            project_points(vertices, points, segment_runs(vertices), *segment_starts(vertices)),
            shapely.line_locate_point(line, shapely.points(points)),
        )
        np.testing.assert_array_equal(
            distance_to_points(vertices, points, segment_runs(vertices)), shapely.distance(line, shapely.points(points))
        )
    centerline = Centerline.from_states(np.column_stack([vertices, np.zeros(len(vertices))]))
    assert centerline.project(points).tolist() == shapely.line_locate_point(line, shapely.points(points)).tolist()
    assert centerline.distance(points).tolist() == shapely.distance(line, shapely.points(points)).tolist()


def test_tridiagonal_curvature_fit_is_the_dense_normal_equations_to_rounding():
    rng = np.random.default_rng(2)
    poses = np.cumsum(rng.normal(0, [1.0, 0.2, 0.05], (400, SIM_STEPS + 1, 3)), axis=1)
    poses[..., 0] += np.arange(SIM_STEPS + 1) * rng.uniform(0, 2, (400, 1))
    poses[:20] = poses[:20, :1]  # standing still: zero velocity, only the penalties hold the fit
    velocity, curvature = fit_profiles(poses)
    old_velocity, old_curvature = old.fit_profiles(poses)
    np.testing.assert_allclose(velocity, old_velocity, rtol=0, atol=1e-12)
    np.testing.assert_allclose(curvature, old_curvature, rtol=0, atol=1e-12)
    one_by_one = np.concatenate([fit_profiles(poses[i : i + 1])[1] for i in range(5)])
    np.testing.assert_array_equal(one_by_one, curvature[:5])  # a plan's profile does not depend on its batch


def test_compiled_heading_unwrap_and_interpolation_replay_numpy():
    rng = np.random.default_rng(3)
    poses = np.cumsum(rng.normal(0, [2, 1, 1.5], (5000, 9, 3)), axis=1)
    poses[:100, :, 2] = rng.choice([np.pi, -np.pi, 0.0, 2 * np.pi, 3 * np.pi], (100, 9))  # unwrap's boundary
    t0 = 1_000_123_457
    knots, query = plan_knot_times_us(t0, 8), query_times_us(t0)
    np.testing.assert_array_equal(interpolate_poses(knots, poses, query), old.interpolate_poses(knots, poses, query))


def test_compiled_comfort_replays_numpy_on_comfortable_and_uncomfortable_series():
    rng = np.random.default_rng(4)
    for steps in (41, 56):  # v1's rollout; v2's history + rollout
        states = np.zeros((6000, steps, 11))
        scale = rng.uniform(0.02, 3.0, (6000, 1, 1))
        states[..., [5, 6, 9, 10]] = (
            np.cumsum(rng.normal(0, 1, (6000, steps, 4)), axis=1)
            * scale
            * [
                0.4,
                0.3,
                0.02,
                0.03,
            ]
        )
        states[..., 2] = np.cumsum(states[..., 9] * 0.1, axis=1) + rng.uniform(-3.2, 3.2, (6000, 1))
        states[..., 2] = (states[..., 2] + np.pi) % (2 * np.pi) - np.pi  # wraps, which phase_unwrap undoes
        for new, replaced in (
            (comfort.is_comfortable_v1, old.is_comfortable_v1),
            (comfort.is_comfortable_v2, old.is_comfortable_v2),
        ):
            expected = replaced(states)
            assert 0.2 < expected.mean() < 0.8  # both outcomes are tested
            np.testing.assert_array_equal(new(states), expected)


def test_compiled_ego_boxes_ddc_and_lane_keeping_replay_the_numpy_and_shapely_code():
    rng = np.random.default_rng(5)
    states = rng.normal(0, 100, (300, 41, 11))
    states[..., 2] = rng.uniform(-7, 7, (300, 41))
    np.testing.assert_array_equal(ego_boxes(states), ego_corners(states[..., 0], states[..., 1], states[..., 2]))
    for cache, rolled in _rollouts(8):
        centers = ego_boxes(rolled)[:, :, 4]
        oncoming = rng.random(rolled.shape[:2]) < rng.uniform(0, 0.6, (len(rolled), 1))
        np.testing.assert_array_equal(
            driving_direction.driving_direction_compliance(centers, oncoming),
            old.driving_direction_compliance(centers, oncoming),
        )
        shifted = centers + rng.normal(0, 0.6, (len(centers), 1, 2))  # some plans drift off the centreline
        crossing = rng.random(rolled.shape[:2]) < 0.1
        np.testing.assert_array_equal(
            lane_keeping.lane_keeping(cache.centerline, shifted, crossing),
            old.lane_keeping(cache.centerline.linestring, shifted, crossing),
        )


def test_culled_collision_and_ttc_kernels_give_the_unculled_ones_scores_and_steps():
    hits, rng = 0, np.random.default_rng(7)
    for cache, rolled in _rollouts(24):
        for version in ("v1", "v2"):
            obs = cache.context(version).observation
            boxes = np.ascontiguousarray(ego_boxes(rolled)[:, :, :4])
            lateral = rng.random(rolled.shape[:2]) < 0.3  # off-road or between lanes: the other rules
            last = min(SIM_STEPS, obs.steps - 1 - 9)
            agent_circles = box_circles(np.ascontiguousarray(obs.corners))
            expected_nc = old.nc_kernel(
                boxes, box_circles(boxes), rolled, lateral, obs.corners, agent_circles, obs.centers, obs.valid,
                obs.is_agent, obs.is_stopped,
            )  # fmt: skip
            expected_ttc = old.ttc_kernel(
                boxes, box_circles(boxes), rolled, lateral, obs.corners, agent_circles, obs.centers, obs.valid,
                np.array(TTC_FUTURE_STEPS, dtype=np.int64), last,
            )  # fmt: skip
            for got, expected in (
                (no_at_fault_collisions(boxes, rolled, lateral, obs), expected_nc),
                (time_to_collision(boxes, rolled, lateral, obs, last), expected_ttc),
            ):
                np.testing.assert_array_equal(got[0], expected[0])
                np.testing.assert_array_equal(got[1], expected[1])
            hits += int((expected_nc[0] < 1).sum() + (expected_ttc[0] < 1).sum())
    assert hits > 100  # contacts were tested, not only clear roads


def test_traffic_light_boxes_are_culled_without_changing_tlc():
    tested = 0
    for index in range(200, 240):  # the frozen plans run red lights in scenes 211, 217, 221, 235 and 238
        scene = generate_scene("synthetic-val", index)
        cache = ScoringCache(scene)
        lights = list(cache.context("v2").red_lights)
        if not lights:
            continue
        rolled = simulate_plans(frozen_plans(scene, index), cache.ego, scene.timestamp_us)
        coords = ego_boxes(rolled)
        polygons = shapely.polygons(coords[..., :4, :])
        expected = old.traffic_light_compliance(polygons, lights)
        np.testing.assert_array_equal(traffic_lights.traffic_light_compliance(coords, lights), expected)
        tested += int((expected == 0).sum())
    assert tested > 0


@pytest.mark.parametrize("horizon", [4.0, 5.0])
def test_grouped_track_interpolation_is_the_per_track_one(horizon):
    from navplan.scoring.observation import interpolate_tracks

    rng = np.random.default_rng(6)
    for index in range(30):
        scene = generate_scene("synthetic-val", index)
        valid = scene.agent_valid & (rng.random(scene.agent_valid.shape) > 0.3)  # tracks seen at some keyframes
        scene = dataclasses.replace(scene, agent_valid=valid)
        got = interpolate_tracks(scene, horizon)
        expected = old.interpolate_tracks(scene, horizon)
        for a, b in zip(got, expected, strict=True):
            np.testing.assert_array_equal(a, b)


def test_compiled_extended_comfort_replays_numpy():
    from navplan.scoring.extended_comfort import extended_comfort

    rng = np.random.default_rng(8)
    n = 8000
    states = np.zeros((n, 46, 11))
    scale = rng.uniform(0.02, 3, (n, 1, 1))
    states[..., [5, 6, 9, 10]] = np.cumsum(rng.normal(0, 1, (n, 46, 4)), axis=1) * scale * [0.4, 0.3, 0.02, 0.03]
    states[..., 2] = np.cumsum(states[..., 9] * 0.1, axis=1) + rng.uniform(-3.2, 3.2, (n, 1))
    states[..., 2] = (states[..., 2] + np.pi) % (2 * np.pi) - np.pi
    current, previous = states[:, 5:].copy(), states[:, :41].copy()  # the previous frame's plan, 0.5 s earlier
    previous[..., [5, 9]] += rng.normal(0, 1, (n, 41, 2)) * rng.uniform(0, 4, (n, 1, 1)) * [1.0, 0.1]
    expected = old.extended_comfort(current, previous)
    assert 0.1 < expected.mean() < 0.9
    np.testing.assert_array_equal(extended_comfort(current, previous), expected)
