"""RL refinement of a diffusion planner's head with PDMS as the reward: ReCogDrive's DiffGRPO on
TorchRL (`spec/recogdrive.md` 2.1), readable top to bottom.

Each step: a TorchRL collector runs the planning env (`rl.torch_env.PlanningEnv`: B scenes x G envs
each) with the stochastic DDIM actor (eta = 1, std floor 0.04, noise clip 5); one scorer call per
scene gives the rewards; `MCAdvantage` on the replay buffer normalises them within each group; the
frozen IL policy samples one chain per scene for the BC term; `DiffGRPOLoss` (REINFORCE by default,
PPO-style ratio clipping with `clip_epsilon`) updates the head, the backbone frozen (asserted).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.objectives.llm import MCAdvantage
from tqdm import tqdm

from policies.branches import OBSERVATION
from policies.planner import DiffusionPlanner
from rl.actor import DiffusionActor
from rl.checkpoint import load_checkpoint, save_checkpoint
from rl.data import evaluate_planner, scene_cache
from rl.losses import DiffGRPOLoss, DiffusionAWRLoss
from rl.reward import RewardWeights
from rl.run_log import RunLog
from rl.torch_env import PlanningEnv

SCORE_NAMES = ("NC", "DAC", "DDC", "EP", "TTC", "C", "TLC", "LK", "HC", "PDMS", "EPDMS")


@dataclass(frozen=True)
class RLConfig:
    init: str = "results/il/fast/best"
    """Folder of the saved IL planner (`DiffusionPlanner.save`): the starting point and the BC reference."""
    scenes: str = "synthetic-train"
    scene_limit: Optional[int] = None
    val_scenes: str = "synthetic-val"
    val_limit: Optional[int] = None
    version: str = "v1"
    """Reward: PDMS ("v1") or EPDMS without EC ("v2")."""
    weights: RewardWeights = field(default_factory=RewardWeights)
    """Weights inside the reward (ReCogDrive trains with progress 10; NAVSIM's default is 5)."""
    steps: int = 100
    scenes_per_step: int = 8
    """B: distinct scenes per optimiser step."""
    group_size: int = 8
    """G: chains sampled per scene (ReCogDrive: 8)."""
    objective: str = "diffgrpo"
    """"diffgrpo" (ReCogDrive: per-step chain log-probs x advantage) or "dawr" (diffusion
    advantage-weighted regression: epsilon-MSE on the sampled plans weighted by exp(A / T))."""
    awr_temperature: float = 1.0
    """DAWR's T on group-normalised advantages (only with objective "dawr")."""
    lr: float = 1e-4
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    gamma_denoising: float = 0.6
    bc_coeff: float = 0.1
    clip_epsilon: Optional[float] = None
    """None: ReCogDrive's one-step REINFORCE; a float: PPO-style ratio clipping (DPPO uses 0.01)."""
    sample_eta: float = 1.0
    """1: ReCogDrive's exploration (chains from noise, DDIM eta = 1); 0: the deterministic chain that is
    evaluated, with N(0, sample_std_floor) added per step (log-probs then use that std too)."""
    sample_std_floor: float = 0.04
    noise_clip: float = 5.0
    logprob_std_floor: float = 0.1
    collector: str = "local"
    """"local" (TorchRL Collector) or "ray" (TorchRL RayCollector on a local Ray instance)."""
    eval_every: int = 25
    checkpoint_every: int = 5
    seed: int = 0
    threads: int = 2
    out: str = "results/rl/fast"
    progress: bool = True


def _cosine(step: int, config: RLConfig) -> float:
    return config.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, step / max(1, config.steps))))


def make_collector(config: RLConfig, actor: DiffusionActor, env_kwargs: dict, start: int):
    """(collector, the local env or None)."""
    frames = config.scenes_per_step * config.group_size
    if config.collector == "ray":
        from torchrl.collectors.distributed import RayCollector

        collector = RayCollector([lambda: PlanningEnv(**env_kwargs, resets=start)], policy=actor, frames_per_batch=frames,
                                 total_frames=frames * (config.steps - start), num_collectors=1, collector_class=Collector,
                                 collector_kwargs={"auto_register_policy_transforms": False},
                                 ray_init_config={"num_cpus": max(2, config.threads), "include_dashboard": False, "log_to_driver": False})
        return collector, None  # the remote copy is pickled with the loaded weights; updates sync after each step
    if config.collector != "local":
        raise ValueError(f"collector must be 'local' or 'ray', got {config.collector!r}")
    env = PlanningEnv(**env_kwargs, resets=start)
    collector = Collector(env, actor, frames_per_batch=frames, total_frames=frames * (config.steps - start), auto_register_policy_transforms=False)
    return collector, env


def refine(config: RLConfig) -> dict:
    torch.set_num_threads(config.threads)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(config), indent=1, default=str))
    planner = DiffusionPlanner.load(config.init)
    planner.backbone.freeze()
    reference = copy.deepcopy(planner).eval()  # the frozen IL policy: BC target
    for p in reference.parameters():
        p.requires_grad_(False)
    trainable = planner.trainable_parameters()
    assert not any(p.requires_grad for p in planner.backbone.parameters()), "the backbone must stay frozen during RL"
    assert {id(p) for p in trainable} <= {id(p) for p in planner.head.parameters()}
    optimizer = torch.optim.AdamW(trainable, lr=config.lr, weight_decay=config.weight_decay, betas=(0.9, 0.95))
    start, best = 0, {"PDMS": -1.0, "step": -1}
    state = load_checkpoint(out / "checkpoint.pt")
    if state is not None:
        planner.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start, best = state["step"], state["best"]
    env_kwargs = dict(num_envs=config.scenes_per_step * config.group_size, group_size=config.group_size,
                      config={"scenes": config.scenes, "scene_limit": config.scene_limit, "observation": OBSERVATION, "version": config.version},
                      weights=config.weights, seed=config.seed)
    logprob_floor = config.logprob_std_floor if config.sample_eta > 0 else config.sample_std_floor
    actor = DiffusionActor(planner, list(PlanningEnv.observation_keys(OBSERVATION)), seed=config.seed, eta=config.sample_eta,
                           std_floor=config.sample_std_floor, noise_clip=config.noise_clip, logprob_std_floor=logprob_floor)
    actor.calls = start
    if config.objective == "diffgrpo":
        loss_module = DiffGRPOLoss(planner, config.gamma_denoising, config.bc_coeff, config.clip_epsilon, logprob_floor, config.sample_eta)
    elif config.objective == "dawr":
        loss_module = DiffusionAWRLoss(planner, config.awr_temperature, bc_coeff=config.bc_coeff)
    else:
        raise ValueError(f"objective must be 'diffgrpo' or 'dawr', got {config.objective!r}")
    frames = config.scenes_per_step * config.group_size
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames))
    buffer.append_transform(MCAdvantage(grpo_size=config.group_size, prompt_key="scene_index", rewards_key=("next", "reward"),
                                        done_key=("next", "done"), trajectory_return="sum"))
    val = scene_cache(config.val_scenes, OBSERVATION, config.val_limit)
    log = RunLog(out, resume_step=start)
    summary = {"start_step": start}
    if start == 0:
        summary["val_before"] = evaluate_planner(planner, val, config.version)
        log.log(0, {f"val_{k}": v for k, v in summary["val_before"].items()})
    collector, env = make_collector(config, actor, env_kwargs, start) if start < config.steps else ([], None)
    started = time.time()
    bar = tqdm(total=config.steps, initial=start, desc="RL", disable=not config.progress)
    step = start
    for batch in collector:
        data = batch.reshape(-1)
        buffer.extend(data)
        data = buffer[:]
        buffer.empty()
        leaders = torch.zeros(len(data), dtype=torch.bool)
        leaders[:: config.group_size] = True
        with torch.no_grad():
            obs = {k: data[k][leaders] for k in actor.in_keys}
            generator = torch.Generator().manual_seed(config.seed * 7_000_003 + step)
            ref = reference.sample(reference.encode(obs), eta=config.sample_eta, generator=generator, std_floor=config.sample_std_floor,
                                   noise_clip=config.noise_clip, explore_std=config.sample_std_floor if config.sample_eta == 0 else 0.0)
        ref_chain = torch.zeros_like(data["chain"])
        ref_chain[leaders] = ref["chain"]
        ref_action = torch.zeros_like(data["action"])
        ref_action[leaders] = ref["plans"].to(ref_action)
        data.set("ref_chain", ref_chain)
        data.set("ref_action", ref_action)
        data.set("bc_mask", leaders.float())
        for group in optimizer.param_groups:
            group["lr"] = _cosine(step, config)
        if config.objective == "dawr":  # the regression's diffusion noise is drawn from (seed, step) too
            losses = loss_module(data, torch.Generator().manual_seed(config.seed * 9_000_011 + step))
        else:
            losses = loss_module(data)
        total = losses["loss_policy"] + losses.get("loss_bc", torch.zeros(()))
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(trainable, config.grad_clip)
        optimizer.step()
        if config.collector == "ray":
            collector.update_policy_weights_()
        step += 1
        values = {"reward": data["next", "reward"].mean().item(), "reward_std": data["next", "reward"].std().item(),
                  "grad_norm": float(grad_norm), "lr": _cosine(step - 1, config),
                  **{k: v.item() for k, v in losses.items()},
                  **{f"train_{name}": data["next", name].mean().item() for name in SCORE_NAMES if ("next", name) in data.keys(True)}}
        if step % config.eval_every == 0 or step == config.steps:
            metrics = evaluate_planner(planner, val, config.version)
            values.update({f"val_{k}": v for k, v in metrics.items()})
            key = "PDMS" if config.version == "v1" else "EPDMS"
            if metrics[key] > best["PDMS"]:
                best = {"PDMS": metrics[key], "step": step}
                planner.save(out / "best")
        log.log(step, values)
        if step % config.checkpoint_every == 0 or step == config.steps:
            save_checkpoint(out / "checkpoint.pt", {"model": planner.state_dict(), "optimizer": optimizer.state_dict(), "step": step, "best": best})
        bar.update(1)
        bar.set_postfix(reward=f"{values['reward']:.3f}")
        if step >= config.steps:
            break
    wall = time.time() - started
    if hasattr(collector, "shutdown"):
        collector.shutdown()
    bar.close()
    log.close()
    summary.update({"best_val": best["PDMS"], "best_step": best["step"], "steps": config.steps, "wall_s": wall,
                    "plans_per_s": (step - start) * frames / wall if wall > 0 else float("nan"),
                    "score_share": env.score_seconds / wall if env is not None and wall > 0 else float("nan")})
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
