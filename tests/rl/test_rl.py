"""RL refinement and imitation learning on TorchRL: log-probs, what an RL step may change, exact
resume after SIGKILL, the Ray collector, and IL + RL end to end on HighwayPlan-v0."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from navplan.envs.scene_cache import scene_cache
from navplan.policies.branches import OBSERVATION
from navplan.policies.exploration import Exploration
from navplan.rl.data import demonstrations
from navplan.rl.imitation import ILConfig, make_planner, train_il
from navplan.rl.refine import RLConfig, refine
from tests.conftest import TINY_HEAD, tiny_il_config, tiny_rl_config

REPO = Path(__file__).resolve().parents[2]


def test_rerunning_a_finished_run_keeps_its_summary_and_log(il_planner, tmp_path):
    """A finished run started again (a bench that reuses its runs) returns what it measured then
    and rewrites nothing: its wall time and throughput are not replaced by the no-op's."""
    rl = tiny_rl_config(il_planner, tmp_path / "rl", steps=2, group_size=2, scene_limit=4, eval_every=2)
    for run, config, folder in (
        (train_il, tiny_il_config(il_planner.parent), il_planner.parent),
        (refine, rl, tmp_path / "rl"),
    ):
        first = run(config) if run is refine else json.loads((folder / "summary.json").read_text())
        written = {
            name: (folder / name).read_bytes() for name in ("summary.json", "config.json", "log.csv", "checkpoint.pt")
        }
        assert json.dumps(run(config)) == json.dumps(first)  # as JSON: NaN sub-scores (TLC on v1) compare equal
        assert {name: (folder / name).read_bytes() for name in written} == written


def _float64_conditioning(planner, count: int = 4) -> dict:
    """The head in float64 and the conditioning of `count` synthetic-mini scenes: a density test
    compares in float64, where float32 kernels' last bits (which differ between CPUs) cannot move it."""
    planner.double()
    obs = demonstrations(scene_cache("synthetic-mini", OBSERVATION, count), progress=False)
    return planner.encode({k: obs[k].double() for k in obs.keys() if k not in ("target", "scene_index")})


def test_chain_log_prob_is_the_density_the_chain_was_sampled_from():
    planner = make_planner("fast", "cpu", TINY_HEAD, False).eval()
    with torch.no_grad():
        for p in planner.head.parameters():
            p.add_(torch.randn_like(p) * 0.05)
        cond = _float64_conditioning(planner)
        out = planner.sample(cond, eta=1.0, generator=torch.Generator().manual_seed(5), std_floor=0.1, noise_clip=1e9)
        log_prob = planner.chain_log_prob(cond, out["chain"], eta=1.0, std_floor=0.1)
    replay = torch.Generator().manual_seed(5)
    torch.randn((4, 8, 3), generator=replay, dtype=torch.float64)  # x_T
    for k, std in enumerate(out["std"].tolist()):
        z = torch.randn((4, 8, 3), generator=replay, dtype=torch.float64)
        density = (-0.5 * z**2 - math.log(std) - 0.5 * math.log(2 * math.pi)).clamp(-5, 2).mean(dim=(1, 2))
        # float64: (mean + std z - mean) / std recovers z to ~1e-15 / std; 1e-9 leaves room
        torch.testing.assert_close(log_prob[:, k], density, atol=1e-9, rtol=0)


def test_smooth_exploration_log_prob_is_the_density_it_was_sampled_from():
    """eta = 0 exploration: pose-correlated noise L z on the last 2 steps, the earlier steps noise-free."""
    from navplan.policies.diffusion import smooth_noise_factor

    planner = make_planner("fast", "cpu", TINY_HEAD, False).eval()
    std, length = 0.03, 2.5
    with torch.no_grad():
        cond = _float64_conditioning(planner)
        out = planner.sample(
            cond,
            eta=0.0,
            generator=torch.Generator().manual_seed(3),
            noise_clip=1e9,
            explore_std=std,
            explore_length=length,
            explore_steps=2,
        )
        log_prob = planner.chain_log_prob(
            cond, out["chain"], eta=0.0, std_floor=std, explore_length=length, explore_steps=2
        )
        clean = planner.sample(cond, eta=0.0)["chain"]
    steps = log_prob.shape[1]
    torch.testing.assert_close(out["chain"][:, : steps - 1], clean[:, : steps - 1])  # the noise-free part of the chain
    assert torch.all(log_prob[:, : steps - 2] == 0)
    factor = smooth_noise_factor(length).double()
    replay = torch.Generator().manual_seed(3)
    for k in range(steps - 2, steps):
        z = torch.randn((4, 8, 3), generator=replay, dtype=torch.float64)
        density = torch.distributions.MultivariateNormal(torch.zeros(8, dtype=torch.float64), scale_tril=std * factor)
        expected = density.log_prob((std * factor @ z).transpose(1, 2)).sum(-1) / 24
        # float64 through a factor of condition number < 1e3 (the kernel's 1e-3 jitter): ~1e-12; 1e-9 leaves room
        torch.testing.assert_close(log_prob[:, k], expected, atol=1e-9, rtol=0)


def test_the_deterministic_baseline_leader_plays_the_evaluated_plan(il_planner):
    from navplan.policies.planner import DiffusionPlanner
    from navplan.rl.actor import DiffusionActor
    from navplan.rl.torch_env import PlanningEnv

    planner = DiffusionPlanner.load(il_planner).eval()
    env = PlanningEnv(num_envs=8, group_size=4, config={"scenes": "synthetic-mini", "observation": OBSERVATION})
    data = env.reset()
    actor = DiffusionActor(
        planner,
        list(PlanningEnv.observation_keys(OBSERVATION)),
        Exploration(eta=0.0, std=0.05, length=2.5),
        leader_every=4,
    )
    actions = actor(data.clone())["action"]
    obs = {k: data[k] for k in actor.in_keys}
    with torch.no_grad():
        evaluated = planner.sample(planner.encode(obs, data["scene_index"]), eta=0.0)["plans"].float()
    # float32 plans in metres from two batchings of the same forward (threads vary by worker): 0.1 mm
    torch.testing.assert_close(actions[::4], evaluated[::4], rtol=1e-5, atol=1e-4)
    assert not torch.allclose(actions[1::4], evaluated[1::4], rtol=1e-5, atol=1e-2)  # explored: std 5 cm


def test_an_rl_step_around_the_evaluated_plan_changes_the_head(il_planner, tmp_path):
    from navplan.policies.planner import DiffusionPlanner

    before = DiffusionPlanner.load(il_planner)
    refine(
        tiny_rl_config(
            il_planner,
            tmp_path / "rl",
            lr=1e-2,
            sample_eta=0.0,
            sample_std_floor=0.03,
            sample_smoothness=2.5,
            baseline="deterministic",
            positive_advantage=True,
            ema_decay=0.9,
        )
    )
    state = torch.load(tmp_path / "rl" / "checkpoint.pt", weights_only=False)
    after = state["model"]
    assert all(torch.equal(v, after[k]) for k, v in before.state_dict().items() if k.startswith("backbone."))
    assert any(not torch.equal(v, after[k]) for k, v in before.state_dict().items() if k.startswith("head."))
    # the average 0.9 x IL + 0.1 x the stepped head
    saved = DiffusionPlanner.load(tmp_path / "rl" / "best").state_dict()
    key = next(k for k, v in before.state_dict().items() if k.startswith("head.") and not torch.equal(v, after[k]))
    torch.testing.assert_close(saved[key], 0.9 * before.state_dict()[key] + 0.1 * after[key])
    torch.testing.assert_close(state["ema"][key], saved[key])


def test_an_rl_step_learns_the_speed_scale_and_bc_drives_the_il_plan_at_it(il_planner, tmp_path):
    import csv

    from tensordict import TensorDict

    from navplan.policies.diffusion import comfort_scaled_plans
    from navplan.policies.planner import DiffusionPlanner
    from navplan.rl.refine import set_bc_references

    summary = refine(
        tiny_rl_config(
            il_planner,
            tmp_path / "rl",
            steps=2,
            objective="plan",
            sample_eta=0.0,
            explore_steps=1,
            sample_std_floor=0.03,
            sample_speed_std=0.15,
            baseline="deterministic",
            speed_scale_lr=0.05,
        )
    )
    state = torch.load(tmp_path / "rl" / "checkpoint.pt", weights_only=False)
    assert state["model"]["head.speed_log_scale"].item() != 0.0
    logged = [
        float(r["speed_scale"]) for r in csv.DictReader((tmp_path / "rl" / "log.csv").open()) if r.get("speed_scale")
    ]
    assert len(logged) == 2 and logged[-1] == pytest.approx(math.exp(state["model"]["head.speed_log_scale"].item()))
    best = DiffusionPlanner.load(tmp_path / "rl" / "best")
    assert summary["speed_scale"] == pytest.approx(best.head.speed_log_scale.exp().item())
    # BC's reference: the frozen IL planner's plan, driven at the scale the head has learnt
    reference = DiffusionPlanner.load(il_planner).eval()
    obs = demonstrations(scene_cache("synthetic-mini", OBSERVATION, 2), progress=False)
    keys = [k for k in obs.keys() if k not in ("target", "scene_index")]
    data = TensorDict(
        {**{k: obs[k] for k in keys}, "chain": torch.zeros(2, 6, 8, 3), "action": torch.zeros(2, 8, 3)}, batch_size=[2]
    )
    config = RLConfig(init=str(il_planner), group_size=1, bc_reference="deterministic")
    set_bc_references(data, reference, config, step=0)
    plain = data["ref_action"].clone()
    set_bc_references(data, reference, config, step=0, speed_scale=torch.tensor(math.log(0.9)))
    # float32 scaling of < 70 m
    torch.testing.assert_close(data["ref_action"][..., :2], 0.9 * plain[..., :2], rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(data["ref_action"][..., 2], plain[..., 2])
    with pytest.raises(ValueError, match="speed_scale_std"):
        RLConfig(init=str(il_planner), speed_scale_std=0.1)  # nothing to explore without a learnt scale
    eased = reference.with_speed_scale(decel_limit=1.5)  # BC eases the scale as the head it trains does
    set_bc_references(data, eased, config, step=0, speed_scale=torch.tensor(math.log(0.9)))
    speeds = torch.linalg.vector_norm(data["ego_status"][:, 4:6], dim=-1)
    torch.testing.assert_close(data["ref_action"], comfort_scaled_plans(plain, 0.9, speeds, 1.5), rtol=1e-4, atol=1e-3)


def test_the_evaluated_plan_objective_moves_the_noise_free_plan_toward_the_better_sample():
    from tensordict import TensorDict

    from navplan.rl.losses import EvaluatedPlanGRPOLoss

    torch.manual_seed(0)
    planner = make_planner("fast", "cpu", TINY_HEAD, False)
    with torch.no_grad():  # a fresh head's x0 estimates sit on the [-1, 1] clamp, where no gradient flows
        for p in planner.head.parameters():
            p.mul_(0.1)
    obs = demonstrations(scene_cache("synthetic-mini", OBSERVATION, 1), progress=False)
    inputs = {k: obs[k] for k in obs.keys() if k not in ("target", "scene_index")}
    group = 4
    with torch.no_grad():
        chain = planner.sample(planner.encode(inputs), eta=0.0)["chain"]
    target = chain[:, -1] + 0.05
    samples = chain.repeat(group, 1, 1, 1)
    samples[1, -1] = target[0]  # the one sample that beat the evaluated plan
    data = TensorDict(
        {
            **{k: v.repeat(group, *[1] * (v.dim() - 1)) for k, v in inputs.items()},
            "chain": samples,
            "advantage": torch.tensor([0.0, 1.0, 0.0, 0.0]),
        },
        batch_size=[group],
    )
    loss = EvaluatedPlanGRPOLoss(planner, Exploration(eta=0.0, std=0.03, length=2.5), group, bc_coeff=0.0)
    optimizer = torch.optim.SGD(planner.trainable_parameters(), lr=1e-3)
    loss(data)["loss_policy"].backward()
    optimizer.step()
    with torch.no_grad():
        after = planner.sample(planner.encode(inputs), eta=0.0)["chain"][:, -1]
    before_gap, after_gap = (chain[:, -1] - target).norm().item(), (after - target).norm().item()
    assert after_gap < before_gap - 1e-4, (before_gap, after_gap)


def test_an_rl_run_explores_an_eased_speed_scale_and_logs_what_moves_it(il_planner, tmp_path):
    import csv

    from navplan.policies.planner import DiffusionPlanner

    refine(
        tiny_rl_config(
            il_planner,
            tmp_path / "rl",
            steps=2,
            eval_every=2,
            objective="plan",
            sample_eta=0.0,
            explore_steps=1,
            sample_std_floor=0.03,
            baseline="deterministic",
            speed_scale_lr=0.05,
            speed_decel_limit=2.0,
            speed_scale_std=0.1,
        )
    )
    rows = list(csv.DictReader((tmp_path / "rl" / "log.csv").open()))
    assert all(r["loss_speed_scale"] != "" for r in rows[1:]) and float(rows[-1]["speed_scale"]) != 1.0
    state = torch.load(tmp_path / "rl" / "checkpoint.pt", weights_only=False)
    assert DiffusionPlanner.load(tmp_path / "rl" / "best").config.dit_config().speed_decel_limit == 2.0
    assert state["model"]["head.speed_log_scale"].item() != 0.0


@pytest.mark.parametrize("winner", [1, 2])
def test_the_learnt_speed_scale_moves_toward_the_scale_of_the_draw_that_scored_better(winner):
    from tensordict import TensorDict

    from navplan.rl.losses import EvaluatedPlanGRPOLoss

    torch.manual_seed(0)
    planner = make_planner("fast", "cpu", TINY_HEAD, False).with_speed_scale(decel_limit=2.0)
    with torch.no_grad():
        for p in planner.head.parameters():
            p.mul_(0.1)
    obs = demonstrations(scene_cache("synthetic-mini", OBSERVATION, 1), progress=False)
    group = 4
    inputs = {
        k: obs[k].repeat(group, *[1] * (obs[k].dim() - 1)) for k in obs.keys() if k not in ("target", "scene_index")
    }
    noise = torch.tensor([0.0, 0.1, -0.1, 0.05])  # row 1 drove 10 % faster, row 2 10 % slower
    with torch.no_grad():
        chain = planner.sample(planner.encode(inputs), eta=0.0, speed_log_noise=noise)["chain"]
    advantage = torch.zeros(group)
    advantage[winner] = 1.0
    data = TensorDict(
        {**inputs, "chain": chain, "advantage": advantage, "speed_log_noise": noise, "ref_chain": chain * 0.9},
        batch_size=[group],
    )
    losses = EvaluatedPlanGRPOLoss(planner, Exploration(eta=0.0, std=0.03), group, bc_coeff=0.1, speed_scale_std=0.1)(
        data
    )
    scale = planner.head.speed_log_scale
    # each row's mean at its drawn scale
    assert torch.autograd.grad(losses["loss_policy"], scale, retain_graph=True, allow_unused=True)[0] is None
    # BC pulls the plans, not s
    assert torch.autograd.grad(losses["loss_bc"], scale, retain_graph=True, allow_unused=True)[0] is None
    (gradient,) = torch.autograd.grad(losses["loss_speed_scale"], scale)
    # descent raises s when the faster draw won, lowers it when the slower one did
    assert (gradient < 0) == (noise[winner] > 0)


def test_train_rl_recipe_sets_defaults_that_explicit_options_override(il_planner, tmp_path):
    import json

    from navplan.evaluation.cli.main import main
    from navplan.policies.planner import DiffusionPlanner

    out = tmp_path / "rl"
    assert (
        main(
            [
                "train-rl",
                "--recipe",
                "evaluated-plan",
                "--init",
                str(il_planner),
                "--steps",
                "1",
                "--scenes-per-step",
                "2",
                "--group-size",
                "4",
                "--scene-limit",
                "8",
                "--val-limit",
                "4",
                "--eval-every",
                "1",
                "--threads",
                "1",
                "--progress",
                "false",
                "--sample-speed-std",
                "0.1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    config = json.loads((out / "config.json").read_text())
    assert config["objective"] == "plan" and config["baseline"] == "deterministic" and config["explore_steps"] == 1
    assert config["steps"] == 1 and config["group_size"] == 4  # given on the command line: over the recipe's 150 and 16
    # over the recipe's 0.15; valid only with its eta 0: validated once, on the merged settings
    assert config["sample_speed_std"] == 0.1
    assert config["scenes"] == "synthetic-rl" and config["normalize_advantage"] is False  # the recipe's, not given
    assert config["speed_scale_lr"] == 0.02 and config["speed_decel_limit"] == 2.0 and config["speed_scale_std"] == 0.1
    # the head RL trained: with its eased scale
    assert DiffusionPlanner.load(out / "best").head.speed_log_scale is not None
    assert (out / "best" / "model.safetensors").exists()


def test_rl_steps_with_the_il_and_plan_anchors_change_the_head_only(il_planner, tmp_path):
    from navplan.policies.planner import DiffusionPlanner

    before = DiffusionPlanner.load(il_planner)
    summary = refine(
        tiny_rl_config(
            il_planner,
            tmp_path / "rl",
            steps=2,
            lr=1e-2,
            sample_eta=0.0,
            sample_std_floor=0.03,
            explore_steps=1,
            objective="plan",
            baseline="deterministic",
            il_coeff=1.0,
            il_batch=4,
            anchor_scenes=4,
            ema_decay=0.9,
        )
    )
    assert summary["best_step"] in (1, 2)  # the (averaged) planner was evaluated on val and saved after each step
    after = torch.load(tmp_path / "rl" / "checkpoint.pt", weights_only=False)["model"]
    assert all(torch.equal(v, after[k]) for k, v in before.state_dict().items() if k.startswith("backbone."))
    assert any(not torch.equal(v, after[k]) for k, v in before.state_dict().items() if k.startswith("head."))
    logged = (tmp_path / "rl" / "log.csv").read_text().splitlines()[0].split(",")
    assert "loss_il" in logged and "loss_anchor" in logged


def test_an_rl_step_changes_the_head_only(il_planner, tmp_path):
    from navplan.policies.planner import DiffusionPlanner

    before = DiffusionPlanner.load(il_planner)
    summary = refine(tiny_rl_config(il_planner, tmp_path / "rl", lr=1e-2))
    # each step logs where its time went, and the summary holds their means
    with open(tmp_path / "rl" / "log.csv") as handle:
        logged = [{k: float(v) for k, v in row.items() if v} for row in csv.DictReader(handle)]
    step = next(row for row in logged if row["step"] == 1 and "score_s" in row)
    assert all(step[key] > 0 for key in ("sample_s", "score_s", "loss_s", "optim_s"))
    total = step["sample_s"] + step["score_s"] + step["loss_s"] + step["optim_s"]
    assert step["score_share"] == pytest.approx(step["score_s"] / total)
    assert summary["step_budget"]["score_s"] == pytest.approx(step["score_s"])
    after = torch.load(tmp_path / "rl" / "checkpoint.pt", weights_only=False)["model"]
    backbone = {k: v for k, v in before.state_dict().items() if k.startswith("backbone.")}
    assert backbone and all(torch.equal(v, after[k]) for k, v in backbone.items())
    head = {k: v for k, v in before.state_dict().items() if k.startswith("head.")}
    assert any(not torch.equal(v, after[k]) for k, v in head.items())


def test_a_dawr_step_changes_the_head_only(il_planner, tmp_path):
    from navplan.policies.planner import DiffusionPlanner

    before = DiffusionPlanner.load(il_planner)
    refine(tiny_rl_config(il_planner, tmp_path / "rl", objective="dawr", lr=1e-2))
    after = torch.load(tmp_path / "rl" / "checkpoint.pt", weights_only=False)["model"]
    assert all(torch.equal(v, after[k]) for k, v in before.state_dict().items() if k.startswith("backbone."))
    assert any(not torch.equal(v, after[k]) for k, v in before.state_dict().items() if k.startswith("head."))


def test_dawr_weights_favour_better_plans_and_ignore_groups_without_spread(il_planner):
    from navplan.policies.planner import DiffusionPlanner
    from navplan.rl.losses import DiffusionAWRLoss

    loss = DiffusionAWRLoss(DiffusionPlanner.load(il_planner), temperature=0.5, max_weight=20.0)
    weights = loss.weights(torch.tensor([1.5, -1.5, 0.0, 0.0, 3.0]))
    assert weights[0] > 1.0 > weights[1] > 0.0 and weights[2] == 0.0 and weights[3] == 0.0
    assert weights[4] == 20.0  # exp(6) clipped


def _run_cli(args: list[str], kill_after_checkpoint: Path | None = None, step: int = 0) -> None:
    command = [sys.executable, "-m", "navplan.evaluation.cli", *args]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    process = subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if kill_after_checkpoint is None:
        _, err = process.communicate(timeout=600)
        assert process.returncode == 0, err.decode()[-2000:]
        return
    deadline = time.time() + 300
    while time.time() < deadline and process.poll() is None:
        if kill_after_checkpoint.exists():
            try:
                if torch.load(kill_after_checkpoint, weights_only=False)["step"] >= step:
                    break
            except Exception:
                pass
        time.sleep(0.05)
    assert process.poll() is None, "the run finished before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()


@pytest.mark.parametrize("kind", ["il", "rl"])
def test_a_run_killed_with_sigkill_resumes_to_the_same_weights(kind, il_planner, tmp_path):
    head = '{"width": 32, "depth": 2, "heads": 2, "mlp_hidden": 32}'
    if kind == "il":
        args = [
            "train-il",
            "--head-overrides",
            head,
            "--train-limit",
            "24",
            "--val-limit",
            "4",
            "--steps",
            "40",
            "--batch-size",
            "8",
            "--eval-every",
            "20",
            "--checkpoint-every",
            "2",
            "--threads",
            "1",
            "--progress",
            "false",
        ]
    else:
        args = [
            "train-rl",
            "--init",
            str(il_planner),
            "--scene-limit",
            "8",
            "--val-limit",
            "4",
            "--steps",
            "16",
            "--scenes-per-step",
            "2",
            "--group-size",
            "4",
            "--eval-every",
            "8",
            "--checkpoint-every",
            "1",
            "--threads",
            "1",
            "--progress",
            "false",
        ]
    _run_cli(args + ["--out", str(tmp_path / "straight")])
    killed = tmp_path / "killed"
    _run_cli(args + ["--out", str(killed)], kill_after_checkpoint=killed / "checkpoint.pt", step=4)
    assert torch.load(killed / "checkpoint.pt", weights_only=False)["step"] < (40 if kind == "il" else 16)
    _run_cli(args + ["--out", str(killed)])
    a = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=False)["model"]
    b = torch.load(killed / "checkpoint.pt", weights_only=False)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.xdist_group("ray")  # one Ray cluster at a time: `ray stop` ends them all
def test_the_ray_collector_path_runs(il_planner, tmp_path):
    pytest.importorskip("ray", reason="ray is part of the test extras")
    summary = refine(tiny_rl_config(il_planner, tmp_path / "ray", steps=2, group_size=2, eval_every=2, collector="ray"))
    assert summary["steps"] == 2 and np.isfinite(summary["best_val"])


def test_il_then_rl_end_to_end_on_highway_plan(tmp_path):
    highway = {"scenes": "highway-24", "val_scenes": "highway-24", "val_limit": 6}
    il = train_il(
        dataclasses.replace(tiny_il_config(tmp_path / "il"), **highway, train_limit=None, steps=8, eval_every=4)
    )
    assert 0.0 <= il["best_val_pdms"] <= 1.0
    rl = refine(
        tiny_rl_config(tmp_path / "il" / "best", tmp_path / "rl", **highway, scene_limit=None, steps=3, eval_every=3)
    )
    log = (tmp_path / "rl" / "log.csv").read_text().splitlines()
    assert len(log) == 1 + 1 + 3 and "train_PDMS" in log[0] and "loss_bc" in log[0]
    assert 0.0 <= rl["best_val"] <= 1.0 and rl["plans_per_s"] > 0


@pytest.mark.parametrize("env_name,scenes", [("HighwayPlan-v0", "highway-24"), ("NavsimPlan-v0", "synthetic-mini")])
def test_sb3_ppo_baselines_train_in_flat_mode(env_name, scenes, tmp_path):
    from navplan.rl.sb3_baselines import SB3Config, train_ppo

    summary = train_ppo(
        SB3Config(
            env=env_name,
            scenes=scenes,
            total_timesteps=128,
            n_steps=64,
            batch_size=32,
            eval_episodes=5,
            out=str(tmp_path / "ppo"),
        )
    )
    assert 0.0 <= summary["eval_mean_reward"] <= 1.0 and (tmp_path / "ppo" / "ppo.zip").exists()
    # the training log, in the run
    assert "time/total_timesteps" in (tmp_path / "ppo" / "progress.csv").read_text().splitlines()[0]


def test_the_planning_env_passes_torchrls_spec_check_and_rewards_pdms():
    from torchrl.envs.utils import check_env_specs

    from navplan.rl.torch_env import PlanningEnv
    from navplan.scoring.planning.baselines import constant_velocity_plan
    from navplan.scoring.scorer import score

    env = PlanningEnv(4, group_size=2, config={"scene_limit": 10}, seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td["scene_index"][0] == td["scene_index"][1] and td["scene_index"][2] == td["scene_index"][3]
    scenes = env.current_scenes
    td["action"] = torch.as_tensor(np.stack([constant_velocity_plan(s) for s in scenes]), dtype=torch.float32)
    out = env.step(td)
    expected = [score(s, td["action"][i].double().numpy()[None]).PDMS[0] for i, s in enumerate(scenes)]
    # the reward is PDMS (float64, in [0, 1]) stored as float32: its rounding is < 6e-8 relative, well inside 1e-6
    np.testing.assert_allclose(out["next", "reward"].flatten().numpy(), expected, rtol=1e-6)
    assert out["next", "done"].all() and set(env.score_names) <= set(out["next"].keys())


def test_a_run_folder_is_reused_only_for_its_own_settings(tmp_path):
    """A finished run is reused at another thread count (a bench re-scoring runs made elsewhere) but
    never under other settings; unfinished work is resumed only at the same count (bit-identical)."""
    from navplan.core.fingerprint import FingerprintMismatch
    from navplan.rl.run_log import claim_run, run_fingerprint

    folder = tmp_path / "rl"
    config = RLConfig(init="a/il/best", out=str(folder), threads=2)
    claim_run(folder, run_fingerprint(config))
    (folder / "checkpoint.pt").write_bytes(b"")  # unfinished
    claim_run(folder, run_fingerprint(config))
    with pytest.raises(FingerprintMismatch, match=r"execution\.threads: 2 \(there\) != 1"):
        claim_run(folder, run_fingerprint(dataclasses.replace(config, threads=1)))
    (folder / "summary.json").write_text("{}")  # finished
    claim_run(folder, run_fingerprint(dataclasses.replace(config, threads=1, out="elsewhere", progress=False)))
    with pytest.raises(FingerprintMismatch, match=r"inputs\.config\.lr: 0\.0001 \(there\) != 0\.0003"):
        claim_run(folder, run_fingerprint(dataclasses.replace(config, lr=3e-4)))
    claim_run(folder, run_fingerprint(dataclasses.replace(config, lr=3e-4)), overwrite=True)
    assert (
        not (folder / "summary.json").exists()
        and json.loads((folder / "fingerprint.json").read_text())["inputs"]["config"]["lr"] == 3e-4
    )


def test_bench_rl_summary_weighs_the_gain_against_its_seed_spread():
    from navplan.evaluation.rl_tables import summarise

    def row(seed, il, rl, lk_rl=100.0):
        return {
            "seed": seed,
            "pdms_il": il,
            "pdms_rl": rl,
            "lk_il": 100.0,
            "lk_rl": lk_rl,
            "hc_il": 90.0,
            "hc_rl": 90.0,
        }

    steady = summarise("fast", [row(0, 78.0, 79.5), row(1, 80.0, 81.4), row(2, 82.0, 83.6)])
    assert abs(steady["gain"] - 1.5) < 1e-9 and abs(steady["gain_spread"] - 0.1) < 1e-9
    assert steady["holds"] and not steady["holds_over_level_spread"]  # the IL levels differ by 2 points per seed
    assert not summarise("fast", [row(0, 78.0, 79.5), row(1, 80.0, 81.4), row(2, 82.0, 83.6, lk_rl=96.0)])[
        "holds"
    ]  # LK fell 1.3 points on average
    assert not summarise("fast", [row(0, 78.0, 81.0), row(1, 80.0, 80.2), row(2, 82.0, 83.6)])[
        "holds"
    ]  # gain 1.6 +- 1.4
    assert "not measured" in steady["ec_drop"]
    with_ec = [
        {**row(0, 78.0, 79.5), "ec_il": 20.0, "ec_rl": 18.0},
        {**row(1, 80.0, 81.4), "ec_il": 20.0, "ec_rl": 20.0},
        {**row(2, 82.0, 83.6), "ec_il": 20.0, "ec_rl": 18.5},
    ]
    # EC fell 1.17 points
    assert abs(summarise("fast", with_ec)["ec_drop"] - 3.5 / 3) < 1e-9 and not summarise("fast", with_ec)["holds"]
    with_ec[0]["ec_rl"] = 19.5
    assert summarise("fast", with_ec)["holds"]


def test_extended_comfort_of_a_planner_is_the_benchmarks_on_consecutive_frames(il_planner, tmp_path):
    """The bench's EC (each frame's plan against the plan made one frame before) is what `navplan
    benchmark` reports on the same real windows; single-frame scenes are refused by name."""
    from navplan.evaluation.benchmark import evaluate
    from navplan.policies.planner import DiffusionPlanner
    from navplan.rl.data import evaluate_extended_comfort
    from tests.conftest import AV2_LOGS as LOGS

    planner = DiffusionPlanner.load(il_planner)
    measured = evaluate_extended_comfort(planner, scene_cache(str(LOGS), OBSERVATION))
    ec = evaluate(str(il_planner), str(LOGS), tmp_path / "ec.parquet", progress=False).column("EC_v2").to_numpy()
    assert measured["windows"] == np.isfinite(ec).sum() > 0
    assert abs(measured["EC"] - np.nanmean(ec)) < 1e-12
    with pytest.raises(ValueError, match="previous frame"):
        evaluate_extended_comfort(planner, scene_cache("synthetic-mini", OBSERVATION, 4))


def test_rl_config_rejects_a_misspelt_choice_at_start():
    with pytest.raises(ValueError, match="RLConfig.baseline must be one of"):
        RLConfig(baseline="determinstic")
    with pytest.raises(ValueError, match="needs sample_eta 0"):
        RLConfig(objective="plan")


def test_bench_rl_plots_val_curves_of_both_baselines(tmp_path):
    from navplan.evaluation.rl_tables import WINDOW, plot_val_curves

    # the deterministic baseline logs the plan's reward
    for branch, extra in (
        ("fast", "reward_deterministic"),
        ("slow", "reward"),
    ):
        log = tmp_path / branch / "seed0" / "rl"
        log.mkdir(parents=True)
        lines = [f"step,val_PDMS,{extra}"] + [
            f"{s},{0.8 if s % 25 == 0 else ''},{0.7 + s / 1000}" for s in range(0, WINDOW + 30)
        ]
        (log / "log.csv").write_text("\n".join(lines) + "\n")
    path = plot_val_curves(tmp_path)
    assert path == tmp_path / "val_curves.png" and path.read_bytes()[:4] == b"\x89PNG"


def test_speed_scaled_exploration_log_prob_is_the_density_it_was_sampled_from():
    """Pose noise plus a common scaling of the plan's x by 1 + N(0, speed_std^2): on x the covariance is
    std^2 L L^T + speed_std^2 u u^T with u the plan's x (metres) x 2 / 66.74, on y and heading std^2 L L^T.

    The head runs in float64 here: in float32 the residuals (x - mean) / 0.03 go through triangular
    solves with factors of condition number up to ~1e3 (the kernel's 1e-3 jitter), so the last bits of
    float32 kernels, which differ between CPUs, moved the density by 1.6e-3 on one machine."""
    from navplan.policies.diffusion import TRAJ_RANGE, smooth_noise_factor

    torch.manual_seed(0)  # the untrained head's plans, whatever ran before
    planner = make_planner("fast", "cpu", TINY_HEAD, False).eval()
    std, length, speed = 0.03, 2.5, 0.1
    with torch.no_grad():
        cond = _float64_conditioning(planner)
        out = planner.sample(
            cond,
            eta=0.0,
            generator=torch.Generator().manual_seed(5),
            noise_clip=1e9,
            explore_std=std,
            explore_length=length,
            explore_steps=1,
            explore_speed_std=speed,
        )
        log_prob = planner.chain_log_prob(
            cond, out["chain"], eta=0.0, std_floor=std, explore_length=length, explore_steps=1, explore_speed_std=speed
        )[:, -1]
        clean = planner.sample(cond, eta=0.0)
    assert log_prob.dtype == torch.float64
    base = (std * smooth_noise_factor(length).double()) @ (std * smooth_noise_factor(length).double()).T
    u = 2 * clean["plans"][..., 0] / float(TRAJ_RANGE[0])  # [4, 8]
    residual = out["chain"][:, -1] - clean["chain"][:, -1]  # [4, 8, 3]
    # float64 (eps 2.2e-16) through factors of condition number < 1e3: both sides agree to ~1e-12; 1e-9 leaves room
    for i in range(4):
        covariances = [base + speed**2 * torch.outer(u[i], u[i]), base, base]
        expected = (
            sum(
                torch.distributions.MultivariateNormal(torch.zeros(8, dtype=torch.float64), c).log_prob(
                    residual[i, :, ch]
                )
                for ch, c in enumerate(covariances)
            )
            / 24
        )
        torch.testing.assert_close(log_prob[i], expected, atol=1e-9, rtol=0)
    assert u.abs().min() > 0.02, "plans this close to the ego would not tell the speed term from the pose noise"
    z = torch.randn((4, 8, 3), generator=torch.Generator().manual_seed(5), dtype=torch.float64)  # the draw, replayed
    for i in range(4):  # sampled with that covariance: x from the widened factor, y and heading from std L (same bound)
        torch.testing.assert_close(
            residual[i, :, 0],
            torch.linalg.cholesky(base + speed**2 * torch.outer(u[i], u[i])) @ z[i, :, 0],
            atol=1e-9,
            rtol=0,
        )
        torch.testing.assert_close(residual[i, :, 1], torch.linalg.cholesky(base) @ z[i, :, 1], atol=1e-9, rtol=0)


@pytest.mark.parametrize("config", [RLConfig, ILConfig], ids=lambda c: c.__name__)
def test_every_option_help_sits_under_its_field(config):
    """`--help` takes a field's text from the string right under it: a string under another string
    is lost and the field above it shows nothing."""
    import ast
    import inspect
    import textwrap

    body = ast.parse(textwrap.dedent(inspect.getsource(config))).body[0].body
    orphans = [
        following.value.value[:40]
        for node, following in zip(body, body[1:], strict=False)
        if isinstance(following, ast.Expr)
        and isinstance(following.value, ast.Constant)
        and not isinstance(node, ast.AnnAssign)
    ]
    assert not orphans, f"{config.__name__}: strings under no field: {orphans}"


def test_a_loss_reads_the_tensordict_keys_it_declares(il_planner):
    from tensordict import TensorDict

    from navplan.policies.planner import DiffusionPlanner
    from navplan.rl.losses import DiffusionAWRLoss

    loss = DiffusionAWRLoss(DiffusionPlanner.load(il_planner), temperature=0.5)
    loss.set_keys(advantage="group_advantage")
    assert loss.tensor_keys.advantage == "group_advantage" and loss.tensor_keys.action == "action"
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(reward="r")
    obs = demonstrations(scene_cache("synthetic-mini", OBSERVATION, 3), progress=False)
    advantage = torch.tensor([1.0, -0.5, 0.0])
    # no "advantage" key: the loss must read the one it was told to
    data = TensorDict(
        {
            **{k: obs[k] for k in obs.keys() if k != "scene_index"},
            "action": obs["target"],
            "group_advantage": advantage,
        },
        batch_size=[3],
    )
    out = loss(data, torch.Generator().manual_seed(0))
    torch.testing.assert_close(out["mean_weight"], loss.weights(advantage).mean())


def test_the_config_exploration_is_what_the_actor_and_the_bc_references_draw_with():
    config = RLConfig(
        sample_eta=0.0, sample_std_floor=0.03, sample_smoothness=2.5, explore_steps=1, sample_speed_std=0.1
    )
    exploration = config.exploration
    assert exploration.sample_kwargs()["explore_std"] == 0.03 and exploration.log_prob_kwargs()["std_floor"] == 0.03
    quiet = exploration.sample_kwargs(explore=False)
    assert quiet["eta"] == 0.0 and quiet["explore_std"] == 0.0 and quiet["explore_speed_std"] == 0.0
    assert RLConfig().exploration.log_prob_kwargs()["std_floor"] == RLConfig().logprob_std_floor  # eta 1: its own floor


@pytest.mark.parametrize("branch", ["fast", "slow"])
def test_plans_from_shared_backbone_tokens_are_the_planners_own(branch):
    """bench-rl plans every arm that shares a backbone's weights from one forward of it: the plans
    must be those the planner makes alone, deterministic and sampled."""
    from navplan.envs.scene_cache import scene_cache
    from navplan.policies.branches import OBSERVATION
    from navplan.rl.data import backbone_tokens_of, planner_plans

    planner = make_planner(branch, "cpu", TINY_HEAD, False)
    cache = scene_cache("synthetic-mini", OBSERVATION, 6)
    tokens = backbone_tokens_of(planner, cache, batch_size=4)
    for eta in (0.0, 1.0):
        alone = planner_plans(planner, cache, batch_size=4, eta=eta, seed=2)
        shared = planner_plans(planner, cache, batch_size=4, eta=eta, seed=2, tokens=tokens)
        np.testing.assert_allclose(shared, alone, atol=1e-6)
    blind = planner_plans(planner, cache, batch_size=4, tokens=np.zeros_like(tokens))  # the tokens are read
    assert not np.allclose(blind, planner_plans(planner, cache, batch_size=4))
