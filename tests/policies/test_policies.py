"""Policies: rule-based planners, backbones x presets, the DiT head, sampling, freezing, persistence."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import shapely
import torch

import navplan.envs  # noqa: F401
from navplan.data.json_scene import load_json_scene
from navplan.envs.observation import ObservationConfig, build_observation
from navplan.policies.backbones import make_backbone
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION, make_branch
from navplan.policies.dit import PRESETS, DiTHead
from navplan.policies.planner import DiffusionPlanner, PlannerConfig
from navplan.policies.rule_based import ConstantVelocityPolicy, LogReplayPolicy, PDMClosedPolicy
from navplan.scoring.cache import ScoringCache
from navplan.scoring.planning.baselines import constant_velocity_plan
from tests.conftest import FEATURES_DIM, vector_files

torch.set_num_threads(1)


BACKBONE_ARGS = {"resnet": {}, "vit": {}, "vector_small": {}, "vector_large": {}, "cached": {"dim": FEATURES_DIM}}


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("backbone", sorted(BACKBONE_ARGS))
def test_every_backbone_and_preset_plans_with_the_right_shapes(backbone, preset, batch):
    planner = DiffusionPlanner(PlannerConfig(backbone=backbone, backbone_kwargs=BACKBONE_ARGS[backbone], head=preset))
    tokens = planner.backbone(planner.tensors(batch))
    assert (
        tokens.dim() == 3
        and tokens.shape[0] == 3
        and tokens.shape[2] == planner.backbone.dim
        and tokens.dtype == torch.float32
    )
    plans = planner.plan(batch)
    assert plans.shape == (3, 8, 3) and plans.dtype == np.float64 and np.all(np.isfinite(plans))
    features = planner.features(batch)
    assert features["backbone"].shape == (3, planner.backbone.dim) and features["decision"].shape == (3, 8, 512)


def test_eta_zero_is_deterministic_and_eta_one_is_seeded(batch):
    planner = make_branch("fast")
    assert np.array_equal(planner.plan(batch, eta=0.0, seed=1), planner.plan(batch, eta=0.0, seed=2))
    a, b, c = (planner.plan(batch, eta=1.0, seed=s) for s in (1, 1, 2))
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_a_frozen_backbone_gets_no_gradient_and_keeps_its_weights(batch):
    planner = DiffusionPlanner(PlannerConfig(backbone="resnet", freeze_backbone=True))
    before = {k: v.clone() for k, v in planner.backbone.state_dict().items()}
    head_before = [p.clone() for p in planner.head.parameters()]
    optimizer = torch.optim.AdamW(planner.trainable_parameters(), lr=1e-2)
    planner.train()
    target = torch.as_tensor(np.stack([constant_velocity_plan_from(batch, i) for i in range(3)]), dtype=torch.float32)
    loss = planner.il_loss(planner.tensors(batch), target, torch.Generator().manual_seed(0))
    loss.backward()
    assert all(p.grad is None for p in planner.backbone.parameters())
    optimizer.step()
    after = planner.backbone.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # BN running stats included: eval mode
    assert not planner.backbone.training
    assert any(not torch.equal(a, b) for a, b in zip(head_before, planner.head.parameters(), strict=False))


def constant_velocity_plan_from(batch, i):
    return ConstantVelocityPolicy().plan({k: v[i : i + 1] for k, v in batch.items()})[0]


def test_save_and_load_give_identical_plans(batch, tmp_path):
    planner = make_branch("slow")
    with torch.no_grad():
        for p in planner.head.parameters():
            p.add_(torch.randn_like(p) * 0.01)  # leave the zero init so the test sees real weights
    planner.save(tmp_path / "slow")
    loaded = DiffusionPlanner.load(tmp_path / "slow")
    assert loaded.config == planner.config
    for eta in (0.0, 1.0):
        assert np.array_equal(planner.plan(batch, eta=eta, seed=3), loaded.plan(batch, eta=eta, seed=3))
    with pytest.raises(FileNotFoundError, match="config.json"):
        DiffusionPlanner.load(tmp_path / "nothing")


def test_a_learnt_speed_scale_starts_as_the_plan_and_scales_only_how_far_it_goes(batch, tmp_path):
    planner = make_branch("fast")
    with torch.no_grad():
        for p in planner.head.parameters():
            p.add_(torch.randn_like(p) * 0.01)
    scaled = planner.with_speed_scale()
    assert scaled.with_speed_scale() is scaled and scaled.config.dit_config().speed_scale
    assert np.array_equal(scaled.plan(batch), planner.plan(batch))  # at scale 1: bit for bit
    with torch.no_grad():
        scaled.head.speed_log_scale.fill_(np.log(0.8))
    before, after = planner.plan(batch), scaled.plan(batch)
    # shrunk toward the ego, inside the clamp; float32 normalise-scale-denormalise of up to ~66 m: a few ulp (< 3e-5 m)
    np.testing.assert_allclose(after[..., :2], 0.8 * before[..., :2], rtol=1e-5, atol=1e-4)
    # headings kept (float32 round trip of < 3.5 rad)
    np.testing.assert_allclose(after[..., 2], before[..., 2], atol=1e-5)
    scaled.save(tmp_path / "scaled")
    assert np.array_equal(DiffusionPlanner.load(tmp_path / "scaled").plan(batch), after)


def _arc_speeds(plans: torch.Tensor) -> torch.Tensor:
    points = torch.cat([plans.new_zeros(plans.shape[0], 1, 3), plans], dim=1)
    return torch.linalg.vector_norm(points[:, 1:, :2] - points[:, :-1, :2], dim=-1) / 0.5


def test_an_eased_speed_scale_keeps_the_path_and_changes_pace_within_its_limit():
    from navplan.policies.diffusion import comfort_scaled_plans

    t = torch.arange(1, 9, dtype=torch.float64) * 0.5
    zeros = torch.zeros(8, dtype=torch.float64)
    cruise = torch.stack([10.0 * t, zeros, zeros], dim=-1)  # 10 m/s straight on
    braking = torch.stack([10.0 * t - 3.0 * t**2, zeros, zeros], dim=-1)  # 6 m/s² from the start
    curve = torch.stack([10.0 * t, 0.02 * (10.0 * t) ** 2, torch.atan(0.04 * 10.0 * t)], dim=-1)
    plans, ego_speed = torch.stack([cruise, braking, curve]), torch.full((3,), 10.0, dtype=torch.float64)
    torch.testing.assert_close(comfort_scaled_plans(plans, 1.0, ego_speed, 1.5), plans)
    slow = comfort_scaled_plans(plans, 0.8, ego_speed, 1.5)
    pace = _arc_speeds(slow[:1])[0]
    drops = -torch.diff(torch.cat([ego_speed[:1], pace]))
    assert drops.max() <= 1.5 * 0.5 + 1e-9 and drops[0] <= 1.5 * 0.25 + 1e-9  # eased in, not braking at once
    assert pace[-1] == pytest.approx(8.0) and pace[0] > 9.5  # it reaches s x the pace, later
    # the plan that brakes at 6 m/s² already slows faster than 1.5 m/s² allows: kept as it was where it does
    braking_pace, own = _arc_speeds(slow[1:2])[0], _arc_speeds(plans[1:2])[0]
    assert torch.all(braking_pace >= 0.8 * own - 1e-9) and braking_pace[0] == pytest.approx(own[0].item())
    path = shapely.LineString(np.vstack([[0.0, 0.0], curve[:, :2].numpy()]))
    # the same path, less far along it
    assert max(path.distance(shapely.Point(p)) for p in slow[2, :, :2].numpy()) < 1e-9
    assert torch.all(slow[2, :, 0] < curve[:, 0])
    fast = _arc_speeds(comfort_scaled_plans(plans[:1], 1.2, ego_speed[:1], 1.5))[0]
    assert fast[0] == pytest.approx(10.0 + 1.5 * 0.25) and fast[-1] == pytest.approx(12.0)  # speeding up is eased too
    scale = torch.tensor(0.9, dtype=torch.float64, requires_grad=True)
    comfort_scaled_plans(plans, scale, ego_speed, 1.5)[..., 0].sum().backward()
    assert scale.grad > 0  # RL can learn the scale through it


def test_an_eased_scale_of_one_keeps_a_plan_that_stands_still_and_turns():
    """Zero-length segments: each pose keeps its own heading, not the first of those at that spot."""
    from navplan.policies.diffusion import comfort_scaled_plans

    x = torch.tensor([2.0, 4.0, 6.0, 6.0, 6.0, 6.0, 8.0, 10.0], dtype=torch.float64)
    heading = torch.tensor([0.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.3, 0.3], dtype=torch.float64)
    plan = torch.stack([x, torch.zeros(8, dtype=torch.float64), heading], dim=-1)[None]
    torch.testing.assert_close(
        comfort_scaled_plans(plan, 1.0, torch.tensor([4.0], dtype=torch.float64), 1.5), plan, atol=1e-12, rtol=0
    )


def test_an_eased_learnt_speed_scale_drives_the_plans_at_their_ego_speed(batch, tmp_path):
    from navplan.policies.diffusion import comfort_scaled_plans

    planner = make_branch("fast")
    eased = planner.with_speed_scale(decel_limit=1.5)
    assert eased.config.dit_config().speed_decel_limit == 1.5
    # at scale 1 the eased path re-traces the plan: positions to float32 rounding of the arc lengths (a few ulp
    # of ~60 m)
    np.testing.assert_allclose(eased.plan(batch), planner.plan(batch), atol=1e-5)
    with torch.no_grad():
        eased.head.speed_log_scale.fill_(np.log(0.8))
    speeds = torch.as_tensor(np.hypot(batch["ego_status"][:, 4], batch["ego_status"][:, 5]), dtype=torch.float64)
    expected = comfort_scaled_plans(torch.as_tensor(planner.plan(batch)), 0.8, speeds, 1.5).numpy()
    # float32 in the head against float64 here: ~1e-5 m
    np.testing.assert_allclose(eased.plan(batch), expected, atol=1e-3)
    eased.save(tmp_path / "eased")
    assert np.array_equal(DiffusionPlanner.load(tmp_path / "eased").plan(batch), eased.plan(batch))


def test_constant_velocity_equals_navsims_agent_on_the_reference_vectors():
    policy = ConstantVelocityPolicy()
    checked = 0
    for path in vector_files():
        item = load_json_scene(path)
        reference = [c for c in item.candidates if c.name == "constant_velocity"]
        if not reference:
            continue
        obs = build_observation(ScoringCache(item.scene), ObservationConfig())
        plan = policy.plan(stack_observations([obs]))[0]
        np.testing.assert_allclose(plan, reference[0].poses, atol=1e-4)  # the files round to 1e-4 m
        # float32 speed (6e-8 relative) x 4 s: < 5e-6 m
        np.testing.assert_allclose(constant_velocity_plan(item.scene), plan, atol=1e-5)
        checked += 1
    assert checked >= 20


def test_scene_policies_refuse_to_plan_without_scenes(batch):
    for policy in (LogReplayPolicy(), PDMClosedPolicy()):
        assert policy.requires_scene
        with pytest.raises(ValueError, match="true scene"):
            policy.plan(batch)


def test_rule_based_scene_policies_follow_envs_planners():
    env = gym.make("NavsimPlan-v0", config={"scene_limit": 2}).unwrapped
    obs, _ = env.reset(options={"scene_index": 1})
    scene = env.scene
    np.testing.assert_array_equal(LogReplayPolicy().plan_one(obs, scene), scene.human_future[:8])
    from navplan.scoring.planning.baselines import pdm_closed_plan

    np.testing.assert_allclose(PDMClosedPolicy().plan_one(obs, scene), pdm_closed_plan(ScoringCache(scene)))


def analytic_dit_parameters(w=384, depth=16, head_dim=48, mlp=1024, decision=512, timestep=256, backbone=1536) -> int:
    """The ReCogDrive small head counted from ReCogDrive's head (arXiv:2506.08052), layer by layer."""
    linear = lambda i, o: i * o + o  # noqa: E731
    encoders = linear(backbone, w) + 2 * 0  # projector
    encoders += linear(12, mlp) + 2 * mlp + linear(mlp, w)  # history Mlp with LayerNorm
    encoders += linear(8, mlp) + 2 * mlp + linear(mlp, w)  # status Mlp
    encoders += linear(3, w) + linear(2 * w, w) + linear(w, w)  # ActionEncoder
    encoders += 8 * w + linear(3 * w, w)  # positional embedding, fusion
    encoders += linear(timestep, w) + linear(w, w)  # TimestepEmbedding
    # norms, attention, qk-norm, SwiGLU, AdaLN
    block = 2 * w + 4 * linear(w, w) + 2 * head_dim + 3 * linear(w, w) + linear(w, 6 * w)
    final = w + linear(w, 2 * w) + linear(w, decision)
    head = linear(decision, mlp) + 2 * mlp + linear(mlp, 3)
    return encoders + depth * block + final + head


def test_paper_preset_parameter_count_matches_the_spec():
    head = DiTHead(PRESETS["paper"], backbone_dim=1536)
    counted = sum(p.numel() for p in head.parameters())
    analytic = analytic_dit_parameters()
    assert abs(counted - analytic) / analytic < 0.01, (counted, analytic)
    assert counted == analytic  # exactly the count derived from the spec, as the README says
    assert 30e6 < counted < 45e6  # ReCogDrive's small DiT head


def test_unknown_backbone_and_missing_raster_are_named(batch):
    with pytest.raises(ValueError, match="unknown backbone 'nope'"):
        make_backbone("nope")
    planner = make_branch("fast")
    no_bev = {k: v for k, v in batch.items() if k != "bev"}
    with pytest.raises(KeyError, match="bev"):
        planner.plan(no_bev)
    assert OBSERVATION == {"bev": True}


def test_timm_backbones_when_timm_is_installed(batch):
    pytest.importorskip(
        "timm", reason="timm is an optional extra (it needs torchvision, which the CPU torch here cannot take)"
    )
    planner = DiffusionPlanner(PlannerConfig(backbone="timm", backbone_kwargs={"model_name": "resnet18"}))
    assert planner.plan(batch).shape == (3, 8, 3)


@pytest.mark.parametrize("policy", [ConstantVelocityPolicy(), LogReplayPolicy()], ids=lambda p: p.name)
def test_plan_in_batches_equals_one_call_and_hands_each_batch_its_scenes(policy):
    from navplan.envs.scene_cache import scene_cache

    cache = scene_cache("synthetic-mini", {})
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    scenes = [e.cache.scene for e in entries]
    whole = policy.plan(obs, scenes if policy.requires_scene else None)
    batched = policy.plan_in_batches(obs, scenes if policy.requires_scene else None, batch=10)
    np.testing.assert_array_equal(batched, whole)
    if policy.requires_scene:  # a scene list that does not line up with the observations is refused
        with pytest.raises(ValueError, match="needs the true scene"):
            policy.plan_in_batches(obs, scenes[:-1], batch=10)


def test_plan_samples_encode_once_and_equal_separate_calls(batch):
    planner = make_branch("slow")
    separate = np.stack([planner.plan(batch)] + [planner.plan(batch, eta=1.0, seed=s) for s in (3, 9)], axis=1)
    assert np.array_equal(planner.plan_samples(batch, [None, 3, 9]), separate)
