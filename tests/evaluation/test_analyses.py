"""Known-answer tests of the representation and behavior analyses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import ortho_group

from navplan.evaluation.behavior import (
    advantage,
    behavior_statistics,
    decisive_wins,
    win_table,
)
from navplan.evaluation.representation import aligned_energy, linear_cka, pca_whitened_cca, permutation_null
from tests.conftest import TINY_HEAD


def test_cka_is_one_on_itself_and_invariant_to_rotation_and_scale():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 16))
    assert linear_cka(x, x) == pytest.approx(1.0)
    rotation = ortho_group.rvs(16, random_state=1)
    assert linear_cka(x, 3.7 * x @ rotation) == pytest.approx(1.0)
    assert linear_cka(x, rng.normal(size=(200, 16))) < 0.2


def test_cca_recovers_planted_canonical_correlations():
    rng = np.random.default_rng(2)
    n, rho = 20000, np.array([0.95, 0.7, 0.3])
    z = rng.normal(size=(n, 3))
    a = z
    b = rho * z + np.sqrt(1 - rho**2) * rng.normal(size=(n, 3))
    # well-conditioned mixing, so that every planted direction survives the 99 %-variance PCA
    x = np.concatenate([a, rng.normal(size=(n, 2))], axis=1) @ (
        np.diag([1.0, 2.0, 0.5, 1.5, 1.0]) @ ortho_group.rvs(5, random_state=3)
    )
    y = np.concatenate([b, rng.normal(size=(n, 3))], axis=1) @ (
        np.diag([2.0, 1.0, 1.0, 0.7, 1.2, 1.0]) @ ortho_group.rvs(6, random_state=4)
    )
    result = pca_whitened_cca(x, y)
    # a sampling tolerance, not a float one: the standard error of a correlation estimate at n = 20,000 is < 0.007
    np.testing.assert_allclose(result.correlations[:3], rho, atol=0.02)
    assert result.count_above(0.8) == 1 and result.mean_at(2) == pytest.approx((0.95 + 0.7) / 2, abs=0.02)


def test_aligned_energy_is_the_share_of_energy_in_the_highly_correlated_directions():
    rng = np.random.default_rng(5)
    n = 5000
    z = rng.normal(size=(n, 1))  # one factor both sides share exactly
    x = np.concatenate([3.0 * z, rng.normal(size=(n, 2))], axis=1)  # energy 9 of 11 in the shared axis
    y = np.concatenate([z, rng.normal(size=(n, 3))], axis=1) @ ortho_group.rvs(4, random_state=6)
    result = pca_whitened_cca(x, y)
    assert result.count_above(0.8) == 1 and result.correlations[0] == pytest.approx(1.0, abs=1e-6)
    # a sampling tolerance: the private axes' sample energies vary by a few per cent at n = 5,000
    assert aligned_energy(x, result.x_directions, result.correlations) == pytest.approx(9 / 11, abs=0.02)
    assert aligned_energy(y, result.y_directions, result.correlations) == pytest.approx(1 / 4, abs=0.02)
    assert aligned_energy(x, result.x_directions, result.correlations, tau=1.1) == 0.0
    # the old definition, mean rho^2, is not that share
    assert np.mean(result.correlations**2) < 0.5


def test_canonical_directions_give_the_canonical_variates_in_general_position():
    rng = np.random.default_rng(11)
    n = 3000
    z = rng.normal(size=(n, 3))
    x = np.concatenate([z, rng.normal(size=(n, 4))], axis=1) @ rng.normal(size=(7, 7)) + 5.0
    y = np.concatenate([0.8 * z + 0.6 * rng.normal(size=(n, 3)), rng.normal(size=(n, 2))], axis=1) @ rng.normal(
        size=(5, 6)
    )
    result = pca_whitened_cca(x, y)
    u, v = (x - x.mean(0)) @ result.x_directions, (y - y.mean(0)) @ result.y_directions
    k = len(result.correlations)
    cross = np.corrcoef(u.T, v.T)[:k, k : 2 * k]  # variate i of x against variate j of y
    np.testing.assert_allclose(np.diag(cross), result.correlations, atol=1e-9)
    np.testing.assert_allclose(cross - np.diag(np.diag(cross)), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.corrcoef(u.T), np.eye(k), atol=1e-9)  # variates uncorrelated within a side
    assert np.all(np.diff(result.correlations) <= 0)


def test_permutation_null_equals_recomputing_on_the_shuffled_pairs():
    rng = np.random.default_rng(12)
    x, y = rng.normal(size=(80, 6)), rng.normal(size=(80, 5)) + rng.normal(size=(80, 1))
    tests = permutation_null(x, y, permutations=1, seed=3)
    order = np.random.default_rng(3).permutation(80)  # the null's one shuffle
    shuffled = pca_whitened_cca(x, y[order])
    assert tests["cka"].null_mean == pytest.approx(linear_cka(x, y[order]), rel=1e-9)
    assert tests["cca_mean@10"].null_mean == pytest.approx(shuffled.mean_at(10), rel=1e-9)
    energy = aligned_energy(x, shuffled.x_directions, shuffled.correlations, tau=0.8)
    assert tests["aligned_energy_x"].null_mean == pytest.approx(energy, abs=1e-12)


def test_permutation_null_calls_independent_features_unremarkable_and_shared_ones_significant():
    rng = np.random.default_rng(7)
    n = 120
    x, y = rng.normal(size=(n, 50)), rng.normal(size=(n, 50))
    independent = permutation_null(x, y, permutations=99, seed=0)
    # the bias the null is there for: CCA on 50 + 50 dimensions and 120 scenes looks aligned
    assert independent["cca_mean@10"].value > 0.8 and independent["cca_mean@10"].p_value > 0.05
    assert independent["cka"].value == pytest.approx(linear_cka(x, y), rel=1e-9)
    assert independent["cka"].p_value > 0.05 and independent["cka"].null_mean > 0.2
    shared = rng.normal(size=(n, 5))
    x2 = np.concatenate([shared, rng.normal(size=(n, 45))], axis=1)
    y2 = np.concatenate([shared, rng.normal(size=(n, 45))], axis=1)
    aligned = permutation_null(x2, y2, permutations=99, seed=0)
    assert aligned["cka"].p_value == pytest.approx(0.01) and aligned["cca_mean@10"].p_value == pytest.approx(0.01)
    assert aligned["cca_count_above_0.8"].value >= 5
    with pytest.raises(ValueError, match="pair the same scenes"):
        permutation_null(x, y[:-1])


def test_win_counting_on_a_hand_made_table():
    a = np.array([[0.9, 0.5, 0.1, 0.8], [0.95, 0.5, 0.2, 0.2]])  # 2 seeds x 4 scenes
    b = np.array([[0.1, 0.5, 0.9, 0.1], [0.2, 0.4, 0.9, 0.9]])
    np.testing.assert_allclose(advantage(a, b), [0.775, 0.05, -0.75, 0.0], atol=1e-12)
    assert decisive_wins(a, b, 0.5) == {"a": 1, "b": 1}  # scene 3 flips between seeds: no decisive win
    assert decisive_wins(a, b, 0.9) == {"a": 0, "b": 0}
    table = win_table(
        a,
        b,
        [("simple_lane_keep",), ("simple_lane_keep",), ("cyclist",), ("cyclist", "simple_lane_keep")],
        {"simple_lane_keep"},
    )
    assert table[0.5]["simple"] == {"a": 1, "b": 0} and table[0.5]["complex"] == {"a": 0, "b": 1}


def test_behavior_statistics_of_known_plans():
    plans = np.zeros((1, 8, 3))
    plans[0, :, 0] = np.cumsum([5.0] * 4 + [2.5] * 4)  # 10 m/s, then 5 m/s from t = 2.5 s
    stats = behavior_statistics(plans)
    assert stats["path_length"] == pytest.approx(30.0) and stats["mean_speed"] == pytest.approx(7.5)
    assert stats["min_long_accel"] == pytest.approx(-10.0) and stats["hard_brake_segments"] == 1
    assert stats["cumulative_deceleration"] == pytest.approx(5.0)


def _planted(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    shared, ux, uy = rng.normal(size=(n, 4)), rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    x = np.concatenate([shared, ux], axis=1) @ rng.normal(size=(6, 12)) + 0.05 * rng.normal(size=(n, 12))
    y = np.concatenate([shared, uy], axis=1) @ rng.normal(size=(6, 10)) + 0.05 * rng.normal(size=(n, 10))
    return x, y, ux, uy


def test_sae_separates_planted_shared_and_unique_factors():
    import torch

    from navplan.evaluation.sae import (
        SAEConfig,
        contributions,
        held_out_split,
        sae_metrics,
        shuffled_control,
        train_sae,
    )

    x, y, ux, uy = _planted()
    torch.set_num_threads(1)
    config = SAEConfig(shared_dim=4, unique_dim=2)
    fit, held_out = held_out_split(len(x))
    assert len(held_out) == 400 and not set(fit) & set(held_out) and len(fit) + len(held_out) == len(x)
    model, sx, sy = train_sae(x[fit], y[fit], config)
    metrics = sae_metrics(model, sx, sy, x[held_out], y[held_out])  # scenes the SAE never saw
    for side in ("x", "y"):
        assert metrics[f"r2_cross_{side}"] >= 0.9 * metrics[f"r2_shared_{side}"]
        assert metrics[f"r2_full_{side}"] > 0.9
    with torch.no_grad():
        _, zux, _, zuy = model.latents(
            torch.as_tensor(sx(x), dtype=torch.float32), torch.as_tensor(sy(y), dtype=torch.float32)
        )
    assert linear_cka(zux.numpy(), ux) >= 0.9 and linear_cka(zuy.numpy(), uy) >= 0.9
    control = shuffled_control(x, y, config, fit, held_out)
    assert control["cka_shared"] <= 0.5 * metrics["cka_shared"]
    assert set(contributions(model, sx(x), sy(y))) == {"x_s", "x_u", "y_s", "y_u"}


def test_plots_write_png_files(tmp_path):
    from navplan.data.synthetic import generate_scene
    from navplan.evaluation import plots
    from navplan.scoring.cache import ScoringCache
    from navplan.scoring.planning.baselines import constant_velocity_plan

    rng = np.random.default_rng(0)
    caches = [ScoringCache(generate_scene("synthetic-mini", i)) for i in range(2)]
    paths = [
        plots.case_gallery(
            [{"cache": c, "plans": {"fast": constant_velocity_plan(c.scene)}} for c in caches], tmp_path / "gallery.png"
        ),
        plots.dualdrive_tradeoff([0.5, 0.8, 1.0], [0.8, 0.79, 0.78], [90, 40, 10], tmp_path / "tradeoff.png"),
        plots.cka_bars({"backbone": 0.2, "decision": 0.5}, tmp_path / "cka.png"),
        plots.cca_spectra({"backbone": np.linspace(0.9, 0.1, 10)}, tmp_path / "cca.png"),
        plots.tsne_by_winner(rng.normal(size=(40, 5)), rng.random(40) > 0.5, tmp_path / "tsne.png"),
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 2000


def test_analysis_of_two_planners_writes_json_and_plots(tmp_path):
    import json

    from navplan.evaluation.analyze import run_analysis
    from navplan.evaluation.sae import SAEConfig
    from navplan.rl.imitation import make_planner

    for name in ("fast", "slow"):
        make_planner(name, "cpu", TINY_HEAD, False).save(tmp_path / name)
    run_analysis(
        str(tmp_path / "fast"),
        str(tmp_path / "slow"),
        "synthetic-mini",
        str(tmp_path / "analysis"),
        limit=24,
        sae=SAEConfig(epochs=5, hidden=32),
        threads=1,
        sae_sweep=True,
    )
    sweep = json.loads((tmp_path / "analysis" / "sae_sweep.json").read_text())
    assert {(r["use_raw_mse"], r["cross_weight"]) for r in sweep} == {
        (raw, w) for raw in (False, True) for w in (0.0, 0.1, 0.2, 0.5, 1.0)
    }
    result = json.loads((tmp_path / "analysis" / "analysis.json").read_text())
    assert 0 <= result["backbone"]["cka"] <= 1 and 0 <= result["decision"]["cka"] <= 1
    assert {"r2_full_x", "r2_cross_y", "shuffled_cka_shared"} <= set(result["sae_decision"])
    assert result["sae_decision"]["held_out_scenes"] + result["sae_decision"]["fit_scenes"] == result["scenes"]
    for level in ("backbone", "decision"):
        null = result[level]["null"]
        assert 0 < null["cka"]["p_value"] <= 1 and null["cca_mean@10"]["permutations"] == 200
        assert 0 <= result[level]["cca_aligned_energy_fast"] <= 1 + 1e-9
    for name in ("cka.png", "cca.png", "tsne_decision.png"):
        assert (tmp_path / "analysis" / name).stat().st_size > 2000


def test_scaled_plans_scale_positions_about_the_ego_and_refuse_bad_scales():
    from navplan.policies.diffusion import scaled_plans

    plans = np.random.default_rng(0).normal(size=(4, 8, 3))
    half = scaled_plans(plans, 0.5)
    np.testing.assert_allclose(half[..., :2], plans[..., :2] / 2)
    np.testing.assert_array_equal(half[..., 2], plans[..., 2])
    np.testing.assert_array_equal(scaled_plans(plans, 1.0), plans)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="speed scale"):
            scaled_plans(plans, bad)
    with pytest.raises(ValueError, match="ego_speed"):
        scaled_plans(plans, 0.9, decel_limit=1.5)
    speeds = np.full(4, 3.0)
    eased = scaled_plans(plans, 0.9, speeds, decel_limit=1.5)
    assert not np.allclose(eased, scaled_plans(plans, 0.9)) and np.isfinite(eased).all()
