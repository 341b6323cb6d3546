"""RL refinement of a diffusion planner's head with PDMS as the reward: ReCogDrive's DiffGRPO on
TorchRL (ReCogDrive, arXiv:2506.08052), readable top to bottom.

Each step: a TorchRL collector runs the planning env (`rl.torch_env.PlanningEnv`: B scenes x G envs
each) with the stochastic DDIM actor (eta = 1, std floor 0.04, noise clip 5); one scorer call per
scene gives the rewards; `MCAdvantage` on the replay buffer normalises them within each group; the
frozen IL policy samples one chain per scene for the BC term; `DiffGRPOLoss` (REINFORCE by default,
PPO-style ratio clipping with `clip_epsilon`) updates the head, the backbone frozen (asserted).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.objectives.llm import MCAdvantage
from tqdm import tqdm

from navplan.core.atomic import write_json
from navplan.core.config_checks import check_positive
from navplan.core.fingerprint import output_lock, read_fingerprint
from navplan.data.scene_source import source_fingerprint
from navplan.envs.scene_cache import scene_cache
from navplan.policies.branches import OBSERVATION
from navplan.policies.diffusion import (
    denormalize_trajectory,
    exploration_log_prob,
    smooth_noise_factor,
)
from navplan.policies.dit import drive_at
from navplan.policies.exploration import Exploration
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.actor import DiffusionActor
from navplan.rl.data import SCORE_NAMES, demonstrations, evaluate_planner, observation_of
from navplan.rl.losses import DiffGRPOLoss, DiffusionAWRLoss, EvaluatedPlanGRPOLoss
from navplan.rl.reward import RewardWeights
from navplan.rl.run_log import RunLog, claim_run, finished_summary, run_fingerprint
from navplan.rl.torch_env import PlanningEnv
from navplan.rl.training import BestCheckpoint, TrainingState, WeightAverage, lr_at, stream_generator
from navplan.sources.catalog import open_source


@dataclass(frozen=True)
class RLConfig:
    init: str = "results/il/fast/best"
    """Folder of the saved IL planner (`DiffusionPlanner.save`): the starting point and the BC reference."""
    scenes: str = "synthetic-train"
    """Training scenes (any scene spec: a split, a data folder, a store, package.module:Name)."""
    scene_limit: int | None = None
    """Only the first N training scenes (None: all)."""
    val_scenes: str = "synthetic-val"
    """Validation scenes: the best checkpoint is chosen by their PDMS (EPDMS with version v2)."""
    val_limit: int | None = None
    """Only the first N validation scenes (None: all)."""
    version: str = "v1"
    """Reward: PDMS ("v1") or EPDMS without EC ("v2")."""
    weights: RewardWeights = field(default_factory=RewardWeights)
    """Weights inside the reward (ReCogDrive trains with progress 10; NAVSIM's default is 5)."""
    steps: int = 100
    """Optimiser steps, one collected batch of B x G plans each."""
    scenes_per_step: int = 8
    """B: distinct scenes per optimiser step."""
    group_size: int = 8
    """G: chains sampled per scene (ReCogDrive: 8)."""
    objective: str = "diffgrpo"
    """"diffgrpo" (ReCogDrive: per-step chain log-probs x advantage), "plan" (`EvaluatedPlanGRPOLoss`:
    the log-prob of each sampled plan around the noise-free chain's output, differentiated through
    the chain; needs sample_eta 0, explore_steps 1) or "dawr" (diffusion
    advantage-weighted regression: epsilon-MSE on the sampled plans weighted by exp(A / T))."""
    baseline: str = "group"
    """"group": advantages normalised around the group mean (ReCogDrive, `MCAdvantage`);
    "deterministic": the first plan of each group is the evaluated noise-free chain and advantages are
    measured from its reward (divided by the group's std): a sample counts as good only if it beats the
    plan the policy would drive now (as DiffusionDriveV2 keeps samples only if they beat the log)."""
    normalize_advantage: bool = True
    """With the deterministic baseline: divide by the group's reward std. Off, advantages stay in
    PDMS units, so an avoided collision outweighs a progress nudge; normalised, the two weigh alike."""
    positive_advantage: bool = False
    """Zero the negative group advantages (DiffusionDriveV2): pull toward the group's better plans
    only, never push away from the worse ones, whose direction says little about where to go."""
    awr_temperature: float = 1.0
    """DAWR's T on group-normalised advantages (only with objective "dawr")."""
    lr: float = 1e-4
    """Peak learning rate of the head."""
    speed_scale_lr: float = 0.0
    """> 0: the head gains a learnt common scale of its plans' positions (`DiTConfig.speed_scale`,
    starting at 1; the slowdown `experiments.speed_scale` sweeps), trained at this lr (following `lr`'s
    schedule), BC's reference driven at it; 0: the head as IL left it (ReCogDrive's has no such
    scale). One number for every scene, so every sample of a step speaks to it."""
    speed_decel_limit: float = 0.0
    """With `speed_scale_lr`: 0 scales every position by s; > 0 drives the path at s times its pace,
    the change eased in at most this many m/s² and never braking harder than the plan itself
    (`DiTConfig.speed_decel_limit`): the slowdown without the HC cost of braking at once."""
    speed_scale_std: float = 0.0
    """With `speed_scale_lr` and objective "plan": each sampled plan drives at its own scale
    s exp(N(0, std^2)) (the group's noise-free plan at s), and s learns from the score of that draw
    (REINFORCE on log s)."""
    optimizer: str = "adamw"
    """"adamw" (ReCogDrive) or "sgd" (momentum 0.9, along the gradient only)."""
    warmup_steps: int = 0
    """Linear warm-up steps before the cosine decay (ReCogDrive: 0)."""
    min_lr: float = 0.0
    """Where the cosine ends at `steps` (ReCogDrive's RL: 0)."""
    weight_decay: float = 1e-4
    """AdamW / SGD weight decay of the head's weights."""
    grad_clip: float = 1.0
    """Clip of the gradient's global norm."""
    gamma_denoising: float = 0.6
    """DiffGRPO's discount over denoising steps: step k weighs gamma^(K-1-k)."""
    bc_coeff: float = 0.1
    """Weight of the BC term toward the frozen IL policy."""
    bc_reference: str = "sample"
    """The BC term's chains: "sample" (ReCogDrive: one chain the frozen IL policy samples per scene,
    with this run's exploration noise) or "deterministic" (the IL policy's noise-free evaluated chain:
    zero gradient until the head drifts from it, then a pull back; no sampling noise in the gradient)."""
    il_coeff: float = 0.0
    """Weight of the imitation loss (epsilon-MSE on human plans of `il_batch` random training scenes)
    added to each RL step, as DiffusionDriveV2 keeps an IL term: an anchor on the logged driving that
    keeps the head where imitation put it while the reward moves it."""
    il_batch: int = 64
    """Training scenes per step in the IL term (with il_coeff > 0)."""
    anchor_scenes: int = 0
    """A trust region in plan space: each step, this many random training scenes have their noise-free
    plan pulled toward the frozen IL policy's (squared distance in the exploration metric, x
    `anchor_coeff`), so a step changes the plans the batch's rewards speak for, not every other
    scene's (where a small drift flips collisions both ways)."""
    anchor_coeff: float = 1.0
    """Weight of the trust-region term (with anchor_scenes > 0)."""
    clip_epsilon: float | None = None
    """None: ReCogDrive's one-step REINFORCE; a float: PPO-style ratio clipping (DPPO uses 0.01)."""
    update_epochs: int = 1
    """Optimiser updates per collected batch. With one, the sampling and the updated policy are the
    same and every ratio is 1; clipping acts only from the second update on (PPO runs several)."""
    sample_eta: float = 1.0
    """1: ReCogDrive's exploration (chains from noise, DDIM eta = 1); 0: the deterministic chain that is
    evaluated, with N(0, sample_std_floor) added per step (log-probs then use that std too)."""
    sample_std_floor: float = 0.04
    """The exploration's std: the per-step floor (sample_eta 1) or the noise's std (sample_eta 0)."""
    sample_smoothness: float = 0.0
    """With sample_eta 0: correlation length (in poses) of the exploration noise along the plan; 0 is
    white noise per pose."""
    explore_steps: int | None = None
    """With sample_eta 0: exploration noise on the last n DDIM steps only (None: every step)."""
    sample_speed_std: float = 0.0
    """With sample_eta 0: std of a common scaling of the plan's longitudinal positions, added to the
    pose noise (braking or pressing on)."""
    noise_clip: float = 5.0
    """With sample_eta 1: the per-step noise is clipped to this many stds."""
    logprob_std_floor: float = 0.1
    """With sample_eta 1: the std floor of the chain log-probs."""
    collector: str = "local"
    """"local" (TorchRL Collector) or "ray" (TorchRL RayCollector on a local Ray instance)."""
    ema_decay: float | None = None
    """Polyak averaging of the head's weights (e.g. 0.95, a window of ~20 steps): evaluated and saved
    instead of the raw weights, which make excursions (a step that flips collisions in many scenes)."""
    eval_every: int = 25
    """Steps between validation evaluations."""
    checkpoint_every: int = 5
    """Steps between checkpoints (a killed run resumes from the last)."""
    seed: int = 0
    """Seeds every random stream of the run (`rl.training.SEED_STREAMS`)."""
    threads: int = 2
    """torch threads."""
    out: str = "results/rl/fast"
    """Run folder: config, fingerprint, log, checkpoint, best planner, summary."""
    progress: bool = True
    """Show a progress bar."""

    @property
    def frames_per_step(self) -> int:
        """Plans collected and scored per optimiser step: B scenes x G plans."""
        return self.scenes_per_step * self.group_size

    @property
    def exploration(self) -> Exploration:
        """How the actor samples, the losses take log-probs and BC draws its references: one object for all three."""
        return Exploration(
            eta=self.sample_eta,
            std=self.sample_std_floor,
            length=self.sample_smoothness,
            steps=self.explore_steps,
            speed_std=self.sample_speed_std,
            noise_clip=self.noise_clip,
            logprob_std_floor=self.logprob_std_floor,
        )

    def __post_init__(self) -> None:
        """Reject a misspelt choice or a bad count at start, not after the first collection."""
        check_positive(
            self,
            integers=(
                "steps",
                "scenes_per_step",
                "group_size",
                "eval_every",
                "checkpoint_every",
                "threads",
                "update_epochs",
            ),
            numbers=("lr",),
            optional=("scene_limit", "val_limit", "explore_steps"),
        )
        for name, allowed in CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"RLConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.sample_speed_std > 0 and self.sample_eta != 0:
            raise ValueError("sample_speed_std scales the deterministic chain's plan: it needs sample_eta 0")
        if self.speed_scale_std > 0 and (self.speed_scale_lr <= 0 or self.objective != "plan"):
            raise ValueError(
                "speed_scale_std explores the learnt speed scale: it needs speed_scale_lr > 0 and objective 'plan'"
            )
        if self.clip_epsilon is not None and (self.update_epochs < 2 or self.objective != "diffgrpo"):
            raise ValueError(
                "clip_epsilon clips the updated policy's ratio to the sampling one, which is 1 on the first "
                "update: it needs update_epochs >= 2 and objective 'diffgrpo'"
            )
        if self.objective == "plan" and (self.sample_eta != 0 or self.explore_steps != 1):
            raise ValueError(
                "objective 'plan' explores around the evaluated plan: it needs sample_eta 0 and explore_steps 1"
            )


CHOICES = {
    "objective": ("diffgrpo", "plan", "dawr"),
    "baseline": ("group", "deterministic"),
    "optimizer": ("adamw", "sgd"),
    "bc_reference": ("sample", "deterministic"),
    "collector": ("local", "ray"),
    "version": ("v1", "v2"),
}


RECIPES: dict[str, dict] = {
    # ReCogDrive's DiffGRPO as coded upstream: chains from noise, group-normalised advantages, BC on sampled chains;
    # on the RL split, scenes no IL run imitates (as every recipe)
    "recogdrive": dict(scenes="synthetic-rl"),
    # group advantages around the evaluated noise-free plan, with a learnt, explored speed scale (docs/experiments.md)
    "evaluated-plan": dict(
        objective="plan",
        sample_eta=0.0,
        explore_steps=1,
        sample_std_floor=0.03,
        sample_smoothness=2.5,
        sample_speed_std=0.15,
        baseline="deterministic",
        normalize_advantage=False,
        positive_advantage=True,
        bc_reference="deterministic",
        scenes="synthetic-rl",
        warmup_steps=10,
        scenes_per_step=16,
        group_size=16,
        lr=1e-3,
        steps=150,
        eval_every=25,
        ema_decay=0.95,
        speed_scale_lr=0.02,
        speed_decel_limit=2.0,
        speed_scale_std=0.1,
    ),
}
"""Named settings for `RLConfig(**RECIPES[name], ...)` (`navplan train-rl --recipe NAME`), one line each on
what it is for."""


@torch.no_grad()
def reference_plans(reference: DiffusionPlanner, demos, batch_size: int = 64) -> torch.Tensor:
    """[S, 8, 3] the frozen IL policy's noise-free x0 (normalised, before the clamp) per training scene."""
    out = []
    for start in range(0, len(demos), batch_size):
        rows = demos[start : start + batch_size]
        out.append(reference.sample(reference.encode(observation_of(rows)), eta=0.0)["chain"][:, -1])
    return torch.cat(out)


def make_collector(config: RLConfig, actor: DiffusionActor, env_kwargs: dict, start: int):
    """(collector, the local env or None)."""
    frames = config.frames_per_step
    if config.collector == "ray":
        from torchrl.collectors.distributed import RayCollector

        collector = RayCollector(
            [lambda: PlanningEnv(**env_kwargs, resets=start)],
            policy=actor,
            frames_per_batch=frames,
            total_frames=frames * (config.steps - start),
            num_collectors=1,
            collector_class=Collector,
            collector_kwargs={"auto_register_policy_transforms": False},
            ray_init_config={"num_cpus": max(2, config.threads), "include_dashboard": False, "log_to_driver": False},
        )
        return collector, None  # the remote copy is pickled with the loaded weights; updates sync after each step
    env = PlanningEnv(**env_kwargs, resets=start)
    collector = Collector(
        env,
        actor,
        frames_per_batch=frames,
        total_frames=frames * (config.steps - start),
        auto_register_policy_transforms=False,
    )
    return collector, env


def set_advantages(data: TensorDictBase, config: RLConfig) -> None:
    """`advantage` per plan: `MCAdvantage`'s group-normalised one, or (deterministic baseline) the
    reward minus that of the group's noise-free first plan, divided by the group's std if
    `normalize_advantage`; negatives zeroed if `positive_advantage`."""
    if config.baseline == "deterministic":
        rewards = data["next", "reward"].reshape(-1, config.group_size)
        advantage = rewards - rewards[:, :1]
        if config.normalize_advantage:
            advantage = advantage / (rewards.std(dim=1, keepdim=True) + 1e-8)
        data.set("advantage", advantage.reshape(data["advantage"].shape).to(data["advantage"]))
    if config.positive_advantage:
        data.set("advantage", data["advantage"].clamp(min=0))


@torch.no_grad()
def set_bc_references(
    data: TensorDictBase,
    reference: DiffusionPlanner,
    config: RLConfig,
    step: int,
    speed_scale: torch.Tensor | None = None,
) -> None:
    """`ref_chain`, `ref_action` and `bc_mask` on each group's first row: the frozen IL policy's chain
    for that scene (sampled with this run's exploration, or its noise-free chain), its noise drawn
    from (seed, step) so a resumed run draws the same; with a learnt `speed_scale` (log) its plan is
    driven at that scale: BC keeps the head's plans near IL's, not the scale near 1, which it would
    otherwise undo by lengthening every plan (the reward alone says how slow is too slow)."""
    leaders = torch.zeros(len(data), dtype=torch.bool)
    leaders[:: config.group_size] = True
    sampled = config.bc_reference == "sample"
    # the leaders' observation and the frozen backbone's tokens, shared with the actor's pass
    cond = reference.encode({k: v[leaders] for k, v in observation_of(data).items()})
    generator = stream_generator(config.seed, "bc_reference", step)
    ref = reference.sample(cond, generator=generator, **config.exploration.sample_kwargs(explore=sampled))
    chain, plans = ref["chain"], ref["plans"]
    # relative to the scale the frozen IL policy drives at (none: 1), eased as the head eases
    if speed_scale is not None:
        own = reference.head.speed_log_scale
        chain[:, -1] = drive_at(
            chain[:, -1],
            (speed_scale - (0.0 if own is None else own)).exp(),
            cond["ego_speed"],
            reference.head.config.speed_decel_limit,
        )
        plans = denormalize_trajectory(chain[:, -1].clamp(-1.0, 1.0))
    ref_chain = torch.zeros_like(data["chain"])
    ref_chain[leaders] = chain
    ref_action = torch.zeros_like(data["action"])
    ref_action[leaders] = plans.to(ref_action)
    data.set("ref_chain", ref_chain)
    data.set("ref_action", ref_action)
    data.set("bc_mask", leaders.float())


def refine(config: RLConfig, overwrite: bool = False) -> dict:
    """Refine (or resume, or return the finished summary of) the run in `config.out`; a folder
    holding another config's run, or one from another init planner, is refused unless `overwrite`.
    The folder is locked meanwhile."""
    with output_lock(config.out):
        return _refine(config, overwrite)


@dataclass
class RLRun:
    """Everything a run's steps read and update, built once by `_build`."""

    config: RLConfig
    out: Path
    planner: DiffusionPlanner
    reference: DiffusionPlanner
    """The frozen IL policy: BC's target and the trust region's anchor."""
    trainable: list
    speed_scale: torch.nn.Parameter | None
    state: TrainingState
    actor: DiffusionActor
    loss_module: torch.nn.Module
    buffer: ReplayBuffer
    val: object
    demos: TensorDictBase | None
    env_kwargs: dict
    anchor_factor: torch.Tensor | None = None
    """The trust region's correlation of the exploration noise along the poses (None: white)."""

    def evaluated_speed_scale(self) -> float:
        """The learnt speed scale of the weights that are evaluated (the average where there is one)."""
        average = self.state.average
        value = self.speed_scale if average is None else average.of(self.planner, self.speed_scale)
        return value.exp().item()


def _refine(config: RLConfig, overwrite: bool) -> dict:
    run = _build(config, overwrite)
    if isinstance(run, dict):  # the run in `out` is finished: its summary
        return run
    state = run.state
    write_json(run.out / "config.json", dataclasses.asdict(config), default=str)
    start = state.step
    log = RunLog(run.out, resume_step=start)
    summary = {"start_step": start}
    if start == 0:
        summary["val_before"] = evaluate_planner(run.planner, run.val, config.version)
        log.log(0, {f"val_{k}": v for k, v in summary["val_before"].items()})
    collector, env = make_collector(config, run.actor, run.env_kwargs, start) if start < config.steps else ([], None)
    started = time.time()
    bar = tqdm(total=config.steps, initial=start, desc="RL", disable=not config.progress)
    waiting, scored = time.perf_counter(), 0.0 if env is None else env.score_seconds
    budgets: list[list[float]] = []
    for batch in collector:
        collect_s = time.perf_counter() - waiting
        values = _step(run, batch, state.step)
        values.update(step_budget(collect_s, None if env is None else env.score_seconds - scored, values))
        budgets.append([values[key] for key in STEP_BUDGET])
        if config.collector == "ray":
            collector.update_policy_weights_()
        state.step += 1
        values.update(_evaluate(run, state.step))
        log.log(state.step, values)
        _checkpoint(run, state.step)
        bar.update(1)
        bar.set_postfix(reward=f"{values['reward']:.3f}")
        if state.step >= config.steps:
            break
        waiting, scored = time.perf_counter(), 0.0 if env is None else env.score_seconds
    wall = time.time() - started
    if hasattr(collector, "shutdown"):
        collector.shutdown()
    bar.close()
    log.close()
    if run.speed_scale is not None and (run.out / "best").exists():  # the scale of the planner saved as best
        summary["speed_scale"] = DiffusionPlanner.load(run.out / "best").head.speed_log_scale.exp().item()
    summary.update(
        {
            "best_val": state.best.score,
            "best_step": state.best.step,
            "steps": config.steps,
            "wall_s": wall,
            "steps_run": state.step - start,  # the steps wall_s timed: a resumed run's last segment only
            "plans_per_s": (state.step - start) * config.frames_per_step / wall if wall > 0 else float("nan"),
            "score_share": env.score_seconds / wall if env is not None and wall > 0 else float("nan"),
            # this process's steps: the mean seconds per step of each part (step_budget)
            "step_budget": dict(zip(STEP_BUDGET, np.mean(budgets, axis=0).tolist(), strict=True)) if budgets else {},
        }
    )
    summary["fingerprint"] = read_fingerprint(run.out)  # what produced this run, in its summary too
    return write_json(run.out / "summary.json", summary)  # as a reader gets it back: NaN as None


def _build(config: RLConfig, overwrite: bool) -> RLRun | dict:
    """Claim the output, load the planner and its frozen copy, the optimiser, the weight average and
    the checkpoint to resume from (the finished run's summary if it is done), then the actor, the
    loss, the buffer and the scenes."""
    torch.set_num_threads(config.threads)
    out = Path(config.out)
    planner = DiffusionPlanner.load(config.init)
    claim_run(
        out,
        run_fingerprint(
            config,
            init=planner.fingerprint(),
            scenes=source_fingerprint(open_source(config.scenes, config.scene_limit)),
            val_scenes=source_fingerprint(open_source(config.val_scenes, config.val_limit)),
        ),
        overwrite,
    )
    if config.speed_scale_lr > 0:
        planner = planner.with_speed_scale(config.speed_decel_limit)
        if planner.head.config.speed_decel_limit != config.speed_decel_limit:
            raise ValueError(
                f"{config.init} has a speed scale eased within {planner.head.config.speed_decel_limit} m/s²; "
                f"speed_decel_limit asks for {config.speed_decel_limit}"
            )
    planner.backbone.freeze()
    reference = copy.deepcopy(planner).eval()  # the frozen IL policy: BC target
    for p in reference.parameters():
        p.requires_grad_(False)
    trainable = planner.trainable_parameters()
    assert not any(p.requires_grad for p in planner.backbone.parameters()), "the backbone must stay frozen during RL"
    assert {id(p) for p in trainable} <= {id(p) for p in planner.head.parameters()}
    speed_scale = planner.head.speed_log_scale
    if speed_scale is not None and config.speed_scale_lr == 0:  # a scale the init planner learnt stays as it is
        speed_scale.requires_grad_(False)
        trainable = planner.trainable_parameters()
    groups = [{"params": [p for p in trainable if p is not speed_scale], "lr_factor": 1.0}]
    if config.speed_scale_lr > 0:  # no weight decay: it would pull the scale toward 1, a prior nothing asked for
        groups.append({"params": [speed_scale], "lr_factor": config.speed_scale_lr / config.lr, "weight_decay": 0.0})
    if config.optimizer == "adamw":
        optimizer = torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay, betas=(0.9, 0.95))
    else:
        optimizer = torch.optim.SGD(groups, lr=config.lr, momentum=0.9, weight_decay=config.weight_decay)
    average = WeightAverage(planner, config.ema_decay) if config.ema_decay else None
    state = TrainingState(out / "checkpoint.pt", planner, optimizer, average, BestCheckpoint(out / "best")).resume()
    if (finished := finished_summary(out, state.step, config.steps)) is not None:
        return finished
    env_kwargs = dict(
        num_envs=config.frames_per_step,
        group_size=config.group_size,
        config={
            "scenes": config.scenes,
            "scene_limit": config.scene_limit,
            "observation": OBSERVATION,
            "version": config.version,
        },
        weights=config.weights,
        seed=config.seed,
    )
    exploration = config.exploration
    actor = DiffusionActor(
        planner,
        list(PlanningEnv.observation_keys(OBSERVATION)),
        exploration,
        seed=config.seed,
        leader_every=config.group_size if config.baseline == "deterministic" else 0,
        speed_scale_std=config.speed_scale_std,
    )
    actor.calls = state.step
    if config.objective == "diffgrpo":
        loss_module = DiffGRPOLoss(
            planner,
            exploration,
            gamma_denoising=config.gamma_denoising,
            bc_coeff=config.bc_coeff,
            clip_epsilon=config.clip_epsilon,
        )
    elif config.objective == "plan":
        loss_module = EvaluatedPlanGRPOLoss(
            planner, exploration, config.group_size, bc_coeff=config.bc_coeff, speed_scale_std=config.speed_scale_std
        )
    else:
        loss_module = DiffusionAWRLoss(planner, temperature=config.awr_temperature, bc_coeff=config.bc_coeff)
    buffer = ReplayBuffer(storage=LazyTensorStorage(config.frames_per_step))
    buffer.append_transform(
        MCAdvantage(
            grpo_size=config.group_size,
            prompt_key="scene_index",
            rewards_key=("next", "reward"),
            done_key=("next", "done"),
            trajectory_return="sum",
        )
    )
    val = scene_cache(config.val_scenes, OBSERVATION, config.val_limit)
    demos = None
    if config.il_coeff > 0 or config.anchor_scenes > 0:
        demos = demonstrations(scene_cache(config.scenes, OBSERVATION, config.scene_limit), progress=False)
        if config.anchor_scenes > 0:
            demos.set("reference_x0", reference_plans(reference, demos))
    return RLRun(
        config,
        out,
        planner,
        reference,
        trainable,
        speed_scale,
        state,
        actor,
        loss_module,
        buffer,
        val,
        demos,
        env_kwargs,
        smooth_noise_factor(exploration.length) if exploration.length > 0 else None,
    )


def _step(run: RLRun, batch: TensorDictBase, step: int) -> dict:
    """One optimiser step on a collected batch: advantages, BC references, the losses (policy, BC and
    the optional IL and trust-region anchors), the update, the weight average; returns the step's log values."""
    config, planner = run.config, run.planner
    loss_started = time.perf_counter()
    data = batch.reshape(-1)
    run.buffer.extend(data)
    data = run.buffer[:]
    run.buffer.empty()
    set_advantages(data, config)
    set_bc_references(data, run.reference, config, step, run.speed_scale if config.speed_scale_lr > 0 else None)
    for group in run.state.optimizer.param_groups:
        group["lr"] = lr_at(step, config) * group.get("lr_factor", 1.0)  # a checkpoint from before the factor: 1
    clip_fractions, optim_s = [], 0.0
    for epoch in range(config.update_epochs):  # the same batch again: the ratio leaves 1 from the second on
        losses = _losses(run, data, step, epoch)
        total = sum(value for key, value in losses.items() if key.startswith("loss_"))
        run.state.optimizer.zero_grad(set_to_none=True)
        total.backward()
        optim_started = time.perf_counter()
        grad_norm = torch.nn.utils.clip_grad_norm_(run.trainable, config.grad_clip)
        run.state.optimizer.step()
        optim_s += time.perf_counter() - optim_started
        if "clip_fraction" in losses.keys():
            clip_fractions.append(float(losses["clip_fraction"]))
    if run.state.average is not None:
        run.state.average.update(planner)
    finished = time.perf_counter()
    rewards = data["next", "reward"]
    return {
        "loss_s": finished - loss_started - optim_s,
        "optim_s": optim_s,
        **({"clip_fraction_max": max(clip_fractions)} if clip_fractions else {}),
        "reward": rewards.mean().item(),
        "reward_std": rewards.std().item(),
        **(
            {"reward_deterministic": rewards.reshape(-1, config.group_size)[:, 0].mean().item()}
            if config.baseline == "deterministic"
            else {}
        ),
        "grad_norm": float(grad_norm),
        "lr": lr_at(step, config),
        **({"speed_scale": run.evaluated_speed_scale()} if run.speed_scale is not None else {}),
        **{k: v.item() for k, v in losses.items()},
        **{
            f"train_{name}": data["next", name].mean().item()
            for name in SCORE_NAMES
            if ("next", name) in data.keys(True)
        },
    }


def _losses(run: RLRun, data: TensorDictBase, step: int, epoch: int) -> TensorDictBase:
    """The step's losses on the collected batch: policy and BC, and the optional IL and trust-region
    anchors (their batches and noise drawn from (seed, step), and epoch after the first: resumable)."""
    config, planner = run.config, run.planner

    def stream(name: str) -> torch.Generator:
        return stream_generator(config.seed, name if epoch == 0 else f"{name}_epoch{epoch}", step)

    if config.objective == "dawr":
        losses = run.loss_module(data, stream("awr_noise"))
    else:
        losses = run.loss_module(data)
    if config.il_coeff > 0:
        anchor = stream("il_anchor")
        rows = run.demos[torch.randint(0, len(run.demos), (config.il_batch,), generator=anchor)]
        losses.set("loss_il", config.il_coeff * planner.il_loss(observation_of(rows), rows["target"], anchor))
    if config.anchor_scenes > 0:
        chosen = torch.randint(0, len(run.demos), (config.anchor_scenes,), generator=stream("plan_anchor"))
        rows = run.demos[chosen]
        x0 = planner.sample(planner.encode(observation_of(rows)), eta=0.0)["chain"][:, -1]
        std = run.actor.exploration.std  # the trust region is measured in the exploration's metric
        distance = exploration_log_prob(x0, x0, std, run.anchor_factor) - exploration_log_prob(
            rows["reference_x0"], x0, std, run.anchor_factor
        )
        losses.set("loss_anchor", config.anchor_coeff * distance.mean())
    return losses


STEP_BUDGET = ("sample_s", "score_s", "loss_s", "optim_s", "score_share")


def step_budget(collect_s: float, score_s: float | None, values: dict) -> dict:
    """Where one RL step's time went: sampling the plans (the collector's wait less the env's
    scoring), scoring them, the loss (advantages, references, forward and backward) and the
    optimiser (clip, step, weight average); `score_share` of their sum. A remote (Ray) collector's
    scoring is not seen here: its whole wait counts as sampling and score_s is NaN."""
    score = float("nan") if score_s is None else score_s
    sample = collect_s - (0.0 if score_s is None else score_s)
    total = collect_s + values["loss_s"] + values["optim_s"]
    return {"sample_s": sample, "score_s": score, "score_share": score / total if total > 0 else float("nan")}


def _evaluate(run: RLRun, step: int) -> dict:
    """At `eval_every`: the evaluated weights on validation, exported as best when they beat the best.
    Returns the validation values to log."""
    config, state = run.config, run.state
    if not (step % config.eval_every == 0 or step == config.steps):
        return {}
    evaluated = state.evaluated()
    metrics = evaluate_planner(evaluated, run.val, config.version)
    state.best.offer(metrics["PDMS" if config.version == "v1" else "EPDMS"], step, evaluated.save)
    return {f"val_{k}": v for k, v in metrics.items()}


def _checkpoint(run: RLRun, step: int) -> None:
    """At `checkpoint_every` (after the step is logged): the checkpoint a killed run resumes from."""
    if step % run.config.checkpoint_every == 0 or step == run.config.steps:
        run.state.save()
