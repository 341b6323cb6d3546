"""Selection wrappers: candidates, the learned scorer, HybridDrive, DualDrive, oracles, gates."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import navplan.envs  # noqa: F401
from navplan.envs.scene_cache import scene_cache
from navplan.policies.base import Policy, stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.rule_based import ConstantVelocityPolicy, LogReplayPolicy, PDMClosedPolicy
from navplan.selection.candidates import candidate_alphas, interpolate
from navplan.selection.dual import DualDrive
from navplan.selection.gates import (
    fast_prior_fallback,
    indicators,
    learned_gate,
    more_unique_wins,
    pair_features,
    shared_dominant,
)
from navplan.selection.hybrid import HybridDrive, hybrid_candidates
from navplan.selection.oracle import BestOfN, oracle_select
from navplan.selection.train_scorer import (
    ScorerTrainConfig,
    build_dataset,
    scorer_quality,
    train_scorer,
)

torch.set_num_threads(1)


class CountingPolicy(Policy):
    def __init__(self, inner: Policy, name: str):
        self.inner, self.name, self.requires_scene, self.calls = inner, name, inner.requires_scene, 0

    def plan(self, obs_batch, scenes=None):
        self.calls += len(obs_batch["ego_status"])
        return self.inner.plan(obs_batch, scenes)


@pytest.fixture(scope="module")
def setting(tmp_path_factory):
    cache = scene_cache("synthetic-mini", OBSERVATION, 12)
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    scenes = [e.cache.scene for e in entries]
    data = build_dataset([ConstantVelocityPolicy(), PDMClosedPolicy()], cache, perturbations=4, progress=False)
    scorer = train_scorer(
        data, ScorerTrainConfig(epochs=3, out=str(tmp_path_factory.mktemp("scorer")), progress=False, threads=1)
    )
    return {"obs": obs, "scenes": scenes, "scorer": scorer, "data": data}


def test_candidates_interpolate_with_both_endpoints_and_circular_headings():
    a = np.zeros((2, 8, 3))
    b = np.zeros((2, 8, 3))
    a[..., 0], b[..., 0] = 10.0, 20.0
    a[..., 2], b[..., 2] = np.pi - 0.1, -np.pi + 0.1  # across the +-pi seam
    c = interpolate(a, b)
    assert c.shape == (2, 11, 8, 3) and list(candidate_alphas()) == [
        1.0,
        0.9,
        0.8,
        0.7,
        0.6,
        0.5,
        0.4,
        0.3,
        0.2,
        0.1,
        0.0,
    ]
    np.testing.assert_allclose(c[:, 0], a)
    np.testing.assert_allclose(c[:, -1], b)
    np.testing.assert_allclose(c[0, 5, 0, 0], 15.0)
    assert np.all(np.abs(np.cos(c[..., 2]) + 1) < 0.03)  # every heading stays near pi, none swings through 0


def test_scorer_predicts_every_subscore_and_a_pdms_shaped_meta_score(setting):
    out = setting["scorer"].score(setting["obs"], setting["data"]["plans"][:12], setting["scenes"])
    given = setting["scorer"].score(
        setting["obs"], setting["data"]["plans"][:12], forecast=setting["data"]["forecast"][:12]
    )
    np.testing.assert_allclose(out["meta"], given["meta"], rtol=1e-6)  # features from the scenes = the dataset's
    with pytest.raises(ValueError, match="pass the scenes"):
        setting["scorer"].score(setting["obs"], setting["data"]["plans"][:12])
    assert set(out) == {"NC", "DAC", "DDC", "TTC", "C", "EP", "meta"}
    assert all(v.shape == (12, setting["data"]["plans"].shape[1]) and np.all((v >= 0) & (v <= 1)) for v in out.values())
    # float32: 6 roundings
    np.testing.assert_allclose(
        out["meta"], out["NC"] * out["DAC"] * (5 * out["EP"] + 5 * out["TTC"] + 2 * out["C"]) / 12, rtol=1e-5
    )
    quality = scorer_quality(setting["scorer"], setting["data"])
    assert "EP_mae" in quality and -1 <= quality["meta_spearman"] <= 1


def test_hybriddrive_drives_the_candidate_its_scorer_ranks_best(setting):
    """The pick is the argmax of the learned scorer's meta-score over the candidates, computed here from
    the scorer itself, not read from HybridDrive's own bookkeeping."""
    fast, slow = ConstantVelocityPolicy(), PDMClosedPolicy()
    plans = HybridDrive([fast, slow], setting["scorer"]).plan(setting["obs"], setting["scenes"])
    candidates = hybrid_candidates([fast.plan(setting["obs"]), slow.plan(setting["obs"], setting["scenes"])])
    meta = setting["scorer"].score(setting["obs"], candidates, setting["scenes"])["meta"]  # [B, C]
    assert plans.shape == (12, 8, 3) and candidates.shape[1] > 2
    for scene, plan in enumerate(plans):
        picked = [c for c in range(candidates.shape[1]) if np.array_equal(candidates[scene, c], plan)]
        assert picked and meta[scene, picked].max() == meta[scene].max(), scene
    assert len({tuple(np.flatnonzero(row == row.max())) for row in meta}) > 1  # not the same pick everywhere


def test_dualdrive_never_calls_slow_above_gamma_and_composes_over_hybrids(setting):
    scorer = setting["scorer"]
    fast = CountingPolicy(ConstantVelocityPolicy(), "fast")
    slow = CountingPolicy(PDMClosedPolicy(), "slow")
    meta = scorer.score(setting["obs"], fast.inner.plan(setting["obs"])[:, None], setting["scenes"])["meta"][:, 0]
    never = DualDrive(fast, slow, scorer, gamma=-1.0)
    np.testing.assert_array_equal(never.plan(setting["obs"], setting["scenes"]), fast.inner.plan(setting["obs"]))
    assert slow.calls == 0 and never.slow_share == 0.0
    gamma = float(np.median(meta))
    dual = DualDrive(fast, slow, scorer, gamma=gamma)
    dual.plan(setting["obs"], setting["scenes"])
    assert slow.calls == int(np.sum(meta < gamma)) == dual.slow_calls
    assert set(dual.last_fallback) == set(np.flatnonzero(meta < gamma))
    assert np.isfinite(dual.latency_ms()["mean_ms"])
    nested = DualDrive(
        HybridDrive([ConstantVelocityPolicy(), LogReplayPolicy()], scorer),
        HybridDrive([PDMClosedPolicy(), LogReplayPolicy()], scorer),
        scorer,
        gamma=1.1,
    )
    assert nested.plan(setting["obs"], setting["scenes"]).shape == (12, 8, 3) and nested.slow_share == 1.0


def test_forecast_features_judge_plans_against_the_observed_agents_only(setting):
    from navplan.scoring.scorer import score_many
    from navplan.selection.forecast import FORECAST_FEATURES, forecast_features

    obs, scenes, plans = setting["obs"], setting["scenes"], setting["data"]["plans"][:12]
    features = forecast_features(obs, scenes, plans)
    assert features.shape == (*plans.shape[:2], len(FORECAST_FEATURES))
    truth = score_many(list(zip(scenes, plans, strict=False)))
    # the map part is the scorer's own
    np.testing.assert_array_equal(features[..., 1], np.stack([r.DAC for r in truth]))
    # an observed agent parked on the first pose of the plan is a collision in the forecast ...
    i = int(np.flatnonzero(obs["agents_mask"].sum(1) < obs["agents_mask"].shape[1])[0])
    one = {k: v[i : i + 1].copy() for k, v in obs.items()}
    slot = int(one["agents_mask"][0].sum())
    pose = plans[i, 0, 3]  # where the first candidate's plan is at 2 s
    one["agents"][0, slot, :8] = [pose[0], pose[1], np.cos(pose[2]), np.sin(pose[2]), 0.0, 0.0, 4.8, 2.0]
    one["agents"][0, slot, 8:] = np.eye(7)[0]
    one["agents_mask"][0, slot] = 1.0
    assert forecast_features(one, scenes[i : i + 1], plans[i : i + 1, :1])[0, 0, 0] == 0.0
    # ... and one the observation does not show changes nothing
    one["agents_mask"][0, slot] = 0.0
    np.testing.assert_array_equal(forecast_features(one, scenes[i : i + 1], plans[i : i + 1]), features[i : i + 1])
    with pytest.raises(ValueError, match="one scene per observation"):
        forecast_features(obs, scenes[:3], plans)


def test_pdm_closeds_rule_picks_the_best_forecast_pdms():
    from navplan.selection.rules import forecast_rule_choice

    # NC, DAC, DDC, TTC, C, progress / 50 m for three candidates of one scene
    features = np.array(
        [
            [[1, 1, 1, 1, 1, 0.4], [0, 1, 1, 1, 1, 0.9], [1, 1, 1, 1, 1, 0.6]],
            [[1, 1, 1, 0, 1, 0.6], [1, 1, 1, 1, 1, 0.5], [1, 0, 1, 1, 1, 0.8]],
        ],
        dtype=float,
    )
    # scene 0: the farthest plan collides, so the next farthest wins; scene 1: TTC outweighs 5 m of progress
    assert forecast_rule_choice(features).tolist() == [2, 1]


def test_the_oracle_is_the_best_candidate_scored_one_at_a_time(setting):
    """The oracle's plan and score against each candidate scored alone with `score` (not the batched
    `score_many` the oracle uses), and the bound it gives HybridDrive on the same candidates."""
    from navplan.scoring import score
    from navplan.scoring.cache import ScoringCache

    fast, slow = ConstantVelocityPolicy(), PDMClosedPolicy()
    candidates = hybrid_candidates([fast.plan(setting["obs"]), slow.plan(setting["obs"], setting["scenes"])])
    plans, best = oracle_select(setting["scenes"], candidates)
    caches = [ScoringCache(scene) for scene in setting["scenes"]]  # built once: each call below scores alone
    alone = np.array(
        [
            [score(scene, plan[None], "v1").PDMS[0] for plan in options]
            for scene, options in zip(caches, candidates, strict=True)
        ]
    )
    np.testing.assert_allclose(best, alone.max(axis=1), rtol=0, atol=1e-12)
    for scene, plan in enumerate(plans):
        assert score(caches[scene], plan[None], "v1").PDMS[0] == pytest.approx(alone[scene].max(), abs=1e-12)
    chosen = HybridDrive([fast, slow], setting["scorer"]).plan(setting["obs"], setting["scenes"])
    hybrid = np.array([score(scene, plan[None], "v1").PDMS[0] for scene, plan in zip(caches, chosen, strict=True)])
    assert np.all(best >= hybrid - 1e-12) and np.any(alone.max(axis=1) > alone.min(axis=1))
    oracle = BestOfN(lambda obs, scenes: candidates)
    assert oracle.requires_scene
    np.testing.assert_array_equal(oracle.plan(setting["obs"], setting["scenes"]), plans)


def test_rule_based_gates_follow_the_papers_formulas():
    slow = indicators(np.array([4.0, 1.0, 9.0]), np.array([1.0, 4.0, 1.0]))
    fast = indicators(np.array([1.0, 1.0, 9.0]), np.array([1.0, 1.0, 9.0]))
    assert more_unique_wins(slow, fast).tolist() == [False, True, False]
    d_bar = (slow["d"] + fast["d"]) / 2
    high = shared_dominant(slow, fast, tau=0.0)  # every scene shared-dominant: compare r_s
    assert high.tolist() == (slow["r_s"] - fast["r_s"] > 0).tolist()
    assert not fast_prior_fallback(slow, fast, tau=0.7, tau_strong=float(d_bar.max()) + 0.1).any()


def test_learned_gates_fit_on_pair_features():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(80, 6)), rng.normal(size=(80, 6))
    label = (x[:, 0] - y[:, 0]) > 0
    features = pair_features(x, y)
    assert features.shape == (80, 18)
    for kind in ("random_forest", "gradient_boosting", "mlp"):
        gate = learned_gate(kind).fit(features[:60], label[:60])
        assert gate.predict(features[60:]).shape == (20,)
    with pytest.raises(ValueError, match="unknown gate"):
        learned_gate("svm")


def test_attention_gate_learns_a_token_rule():
    from navplan.selection.gates import AttentionGate

    rng = np.random.default_rng(1)
    tokens = rng.normal(size=(120, 5, 8)).astype(np.float32)
    feature = rng.normal(size=(120, 4)).astype(np.float32)
    label = tokens[:, :, 0].mean(axis=1) > 0
    gate = AttentionGate(epochs=150).fit((tokens[:90], feature[:90]), label[:90])
    assert np.mean(gate.predict((tokens[90:], feature[90:])) == label[90:]) > 0.7


def test_study_aggregates_seeds_with_spread():
    from navplan.evaluation.selection_tables import aggregate_selection as aggregate

    def one(seed, fast, hybrid):
        rows = [
            {"method": m, "PDMS": v}
            for m, v in (
                ("fast", fast),
                ("slow", 0.5),
                ("fast_best_of_3", fast),
                ("fast_best_of_6", fast),
                ("slow_best_of_3", 0.5),
                ("slow_best_of_6", 0.5),
                ("oracle_best_of_2", 0.9),
                ("oracle_best_of_11", 0.95),
                ("hybriddrive", hybrid),
            )
        ]
        rows.append({"method": "dualdrive", "PDMS": fast, "slow_share": 0.2, "mean_ms": 10.0, "gamma": 0.5})
        return {
            "rows": rows,
            "seed": seed,
            "scenes": 4,
            "scorer_quality": {"NC_auc": 0.8},
            "dualdrive_sweep": [{"fast_share": 1.0, "PDMS": fast, "mean_ms": 5.0}],
            "tail_risk": {"hybriddrive": {"0.2": 1, "0.5": 0}},
            "latency_ms": {"hybrid": 40.0},
            "candidates": {"ranking_auc": {"all_pairs": {"auc": 0.6 + seed / 10, "pairs": 10}}, "none": None},
            "paired": {
                "val_best_single": "slow" if seed == 2 else "fast",
                "methods": {
                    "hybriddrive": {"oracle_gap_closed": {"share": seed / 10}},
                    "dualdrive": {"oracle_gap_closed": None if seed == 1 else {"share": 0.3 + seed / 10}},
                },
            },
        }

    summary = aggregate([one(0, 0.70, 0.80), one(1, 0.72, 0.80), one(2, 0.74, 0.83)])
    rows = {r["method"]: r for r in summary["rows"]}
    assert abs(rows["fast"]["PDMS"] - 0.72) < 1e-12 and abs(rows["fast"]["spread"] - 0.02) < 1e-12
    assert abs(summary["checks"]["hybrid_gain_over_better_branch"] - 0.09) < 1e-12
    assert summary["checks"]["hybrid_beats_better_branch_by_2_spreads"]  # 0.09 > 2 x max(0.0173, 0.02)
    assert summary["checks"]["hybrid_gain_exceeds_2_paired_spreads"]  # per-seed gains 0.10, 0.08, 0.09: 0.09 > 2 x 0.01
    assert (
        summary["checks"]["dual_latency_vs_hybrid"] == 4.0
        and summary["checks"]["within_best_of_6_below_cross_best_of_2"]
    )
    # against the single planner val chose per seed (seed 2 chose the weaker slow branch: gain 0.33)
    assert summary["checks"]["hybriddrive_gain_over_val_best_single"] == pytest.approx((0.10 + 0.08 + 0.33) / 3)
    assert summary["val_best_single"] == ["fast", "fast", "slow"] and len(summary["paired"]) == 3
    checks = summary["checks"]  # the oracle gap each wrapper closes, over the seeds that have one
    assert checks["hybriddrive_oracle_gap_closed"] == pytest.approx(0.1)
    assert checks["hybriddrive_oracle_gap_closed_spread"] == pytest.approx(0.1)
    assert checks["dualdrive_oracle_gap_closed"] == pytest.approx(0.4)  # seed 1 had no gap to close
    mean_auc = {"all_pairs": {"auc": pytest.approx(0.7), "pairs": 10.0}}
    assert summary["candidates"] == {"ranking_auc": mean_auc, "none": None}


def test_candidate_diagnostics_read_headroom_calibration_and_ranking():
    """Why interpolations help or not: hand-made scenes whose headroom, within-scene ranking AUC
    (ties in the score count half, ties in the truth are not counted) and picks are known."""
    from navplan.evaluation.selection_tables import candidate_diagnostics

    truth = np.array([[0.5, 0.9, 0.6, 0.4], [0.8, 0.7, 0.6, 0.5], [1.0, 1.0, 1.0, 1.0], [0.2, 0.2, 0.2, 0.3]])
    meta = np.array([[0.5, 0.9, 0.6, 0.4], [0.4, 0.3, 0.1, 0.2], [0.0, 0.0, 0.0, 0.0], [0.7, 0.7, 0.7, 0.7]])
    out = candidate_diagnostics(truth, meta, np.array([1.0, 0.7, 0.3, 0.0]))
    assert out["headroom"]["interior_beats_both_endpoints_share"] == 0.25
    assert out["headroom"]["mean_gain_where_it_does"] == pytest.approx(0.4)
    assert out["headroom"]["oracle_of_all_minus_oracle_of_endpoints"] == pytest.approx(0.1)
    auc = out["ranking_auc"]
    assert auc["all_pairs"] == {"auc": pytest.approx(12.5 / 15), "pairs": 15}
    assert auc["endpoint_pair"] == {"auc": pytest.approx(2.5 / 3), "pairs": 3}
    assert auc["interior_with_endpoint"] == {"auc": pytest.approx(0.8), "pairs": 10}
    assert out["scorer_picks"] == {
        "interior_share": 0.25,
        "pdms_of_interior_picks": pytest.approx(0.9),
        "pdms_of_its_endpoint_pick_there": pytest.approx(0.5),
    }
    first = out["per_candidate"][0]
    assert first["alpha"] == 1.0 and first["true_pdms"] == pytest.approx(0.625)
    assert first["mae"] == pytest.approx((0 + 0.4 + 1.0 + 0.5) / 4) and first["picked_share"] == 0.75
    with pytest.raises(ValueError, match="scenes, 4"):
        candidate_diagnostics(truth[:, :3], meta[:, :3], np.array([1.0, 0.7, 0.3, 0.0]))


def test_gating_table_over_seeds_is_the_mean_and_spread_of_the_seed_files(tmp_path):
    import json

    import pytest

    from navplan.evaluation.selection_tables import aggregate_gating

    def seed_file(seed, fast, tau, scenes=4):
        path = tmp_path / f"gating_seed{seed}_{scenes}.json"
        path.write_text(
            json.dumps(
                {
                    "seed": seed,
                    "scenes": scenes,
                    "rows": [
                        {"method": "fast", "PDMS": fast},
                        {"method": "rule_shared_dominant", "PDMS": 0.8, "tau": tau},
                    ],
                }
            )
        )
        return path

    summary = aggregate_gating([seed_file(0, 0.70, 0.9), seed_file(1, 0.74, 0.6)], tmp_path / "gating.json")
    fast, rule = summary["rows"]
    assert (
        abs(fast["PDMS"] - 0.72) < 1e-12
        and abs(fast["spread"] - 0.04 / 2**0.5) < 1e-12
        and fast["per_seed"] == [0.70, 0.74]
    )
    assert rule["tau"] == [0.9, 0.6] and json.loads((tmp_path / "gating.json").read_text())["seeds"] == [0, 1]
    with pytest.raises(ValueError, match="different test sizes"):
        aggregate_gating([seed_file(0, 0.7, 0.9), seed_file(1, 0.7, 0.9, scenes=8)])


def test_rq3_measures_the_wrappers_against_the_single_planner_best_on_val_not_on_test():
    from navplan.evaluation.selection_tables import val_chosen

    singles = {
        "fast": {"val": np.array([0.5, 0.75]), "test": np.array([0.95, 0.95])},  # best on test
        "slow": {"val": np.array([0.75, 0.75]), "test": np.array([0.80, 0.80])},  # best on val
        "control_vit": {"val": np.array([0.5, 1.0]), "test": np.array([0.90, 0.90])},  # ties slow on val, exactly
    }
    assert val_chosen(singles) == "slow"
    assert val_chosen({"fast": singles["fast"], "control_vit": singles["control_vit"]}) == "control_vit"


def test_constant_acceleration_forecast_features_read_the_observed_history_only(setting):
    """The forecast model is a switch: constant velocity unchanged by default; constant acceleration
    estimated from the observation's own history keyframes, differing where an agent changed speed."""
    from navplan.selection.forecast import forecast_features, observed_accelerations

    obs, scenes, plans = setting["obs"], setting["scenes"], setting["data"]["plans"][:12, :4]
    steady = forecast_features(obs, scenes, plans)
    np.testing.assert_array_equal(forecast_features(obs, scenes, plans, "constant_velocity"), steady)
    changing = forecast_features(obs, scenes, plans, "constant_acceleration")
    assert changing.shape == steady.shape
    accel = [
        observed_accelerations(obs["agents"][i], obs["agents_history"][i], obs["agents_history_mask"][i])
        for i in range(len(scenes))
    ]
    assert any(np.abs(a).max() > 0.1 for a in accel)
    still = [i for i, a in enumerate(accel) if not np.any(a[obs["agents_mask"][i] > 0.5])]
    for i in still:  # nobody changed speed: the two forecasts agree
        np.testing.assert_array_equal(changing[i], steady[i])
    history = obs["agents_history"].copy()
    history[..., :2] += 1.0  # a rigid shift of every past keyframe: speeds, and so accelerations, unchanged
    shifted = {**obs, "agents_history": history}
    np.testing.assert_allclose(forecast_features(shifted, scenes, plans, "constant_acceleration"), changing)
    with pytest.raises(ValueError, match="forecast model must be one of"):
        forecast_features(obs, scenes, plans, "oracle")


def test_the_decisive_pair_auc_counts_only_pairs_whose_true_pdms_differ_by_more_than_the_gap():
    from navplan.evaluation.selection_tables import candidate_diagnostics

    truth, meta = np.array([[1.0, 0.5, 0.45]]), np.array([[0.2, 0.9, 0.1]])
    auc = candidate_diagnostics(truth, meta, np.array([1.0, 0.5, 0.0]))["ranking_auc"]
    assert auc["decisive_pairs"] == {"auc": 0.5, "pairs": 2}  # (0, 1) ranked wrong, (0, 2) right
    assert auc["all_pairs"] == {"auc": pytest.approx(2 / 3), "pairs": 3}


def test_the_pairwise_rank_loss_rewards_the_true_order_within_a_scene_and_ignores_ties():
    from navplan.selection.scorer import pairwise_rank_loss

    truth = torch.tensor([[0.9, 0.5, 0.1], [0.3, 0.3, 0.3]])
    right = pairwise_rank_loss(torch.tensor([[0.8, 0.4, 0.0], [0.9, 0.0, 0.5]]), truth)
    wrong = pairwise_rank_loss(torch.tensor([[0.0, 0.4, 0.8], [0.9, 0.0, 0.5]]), truth)
    assert right < wrong  # the second scene's ties count in neither
    assert pairwise_rank_loss(torch.rand(2, 3), torch.full((2, 3), 0.5)) == 0.0


def test_a_scorer_trained_with_the_pairwise_loss_saves_its_weight(setting, tmp_path):
    import json

    scorer = train_scorer(
        setting["data"],
        ScorerTrainConfig(epochs=1, out=str(tmp_path / "s"), progress=False, threads=1, pairwise_weight=1.0),
    )
    assert json.loads((tmp_path / "s" / "train.json").read_text())["config"]["pairwise_weight"] == 1.0
    assert np.isfinite(scorer.score(setting["obs"], setting["data"]["plans"][:12], setting["scenes"])["meta"]).all()
