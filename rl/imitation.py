"""Imitation learning of a diffusion planner on TorchRL / TensorDict, CleanRL-style: the config,
then the loop in plain sight.

Demonstrations are TensorDicts (observation + human plan) from any scene source; the loss is the
epsilon-MSE `DiffusionILLoss`; AdamW with linear warm-up then cosine decay, gradient clipping,
optional EMA. The image backbone may train jointly or stay frozen. Checkpoints are chosen by PDMS
on the validation scenes (not by distance to the human plan) and written atomically; a killed run
resumes exactly (same data order and noise: both are drawn from (seed, step)).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from navplan.core.atomic import write_json
from navplan.core.config_checks import check_positive
from navplan.core.fingerprint import file_digest, output_lock, read_fingerprint
from navplan.data.scene_source import source_fingerprint
from navplan.envs.scene_cache import scene_cache
from navplan.policies.branches import BRANCHES, OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.data import demonstrations, evaluate_planner, observation_of
from navplan.rl.losses import DiffusionILLoss
from navplan.rl.pretrain import WEIGHTS, load_pretrained
from navplan.rl.run_log import RunLog, claim_run, finished_summary, run_fingerprint
from navplan.rl.training import BestCheckpoint, TrainingState, WeightAverage, lr_at, stream_generator
from navplan.sources.catalog import open_source


@dataclass(frozen=True)
class ILConfig:
    branch: str = "fast"
    """Planner to train: a demo branch name ("fast", "slow")."""
    backbone: str | None = None
    """Another `policies.backbones` name instead of the branch's (e.g. "cached" over `features`)."""
    backbone_kwargs: dict = field(default_factory=dict)
    """Keyword arguments of the backbone."""
    observation: dict = field(default_factory=lambda: dict(OBSERVATION))
    """The env's observation config (`bev`, `features_path`, sizes) for training and validation."""
    head: str = "cpu"
    """DiT preset ("cpu", "paper")."""
    head_overrides: dict = field(default_factory=dict)
    """DiTConfig fields to change (width, depth, ...)."""
    freeze_backbone: bool = False
    """Keep the backbone fixed (the paper's VLM branch) or train it jointly (its vision branch)."""
    backbone_init: str | None = None
    """A pretraining run's folder (`rl.pretrain`) whose backbone weights the planner starts from."""
    init: str | None = None
    """A saved planner to continue from (IL continued: `make bench-rl`'s more-IL control); its
    weights replace the branch's fresh ones, `backbone_init` included."""
    scenes: str = "synthetic-train"
    """Training scene source (split, highway-N, folder, store)."""
    train_limit: int | None = None
    """Only the first N training scenes (None: all)."""
    val_scenes: str = "synthetic-val"
    """Validation source: checkpoints are chosen by its PDMS."""
    val_limit: int | None = None
    """Only the first N validation scenes (None: all)."""
    steps: int = 2000
    """Optimiser steps."""
    batch_size: int = 64
    """Demonstrations per step."""
    lr: float = 1e-3
    """Peak learning rate (ReCogDrive: 1e-4 over 200 GPU epochs; a CPU run needs larger steps)."""
    min_lr: float = 1e-6
    """Where the cosine decay ends at `steps`."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    betas: tuple = (0.9, 0.95)
    """AdamW betas."""
    warmup_steps: int = 100
    """Linear warm-up steps before the cosine decay."""
    grad_clip: float = 1.0
    """Clip of the gradient's global norm."""
    ema_decay: float | None = None
    """Keep an EMA of the weights and evaluate / export it (None = off)."""
    eval_every: int = 250
    """Steps between validation evaluations."""
    checkpoint_every: int = 50
    """Steps between checkpoints (a killed run resumes from the last)."""
    seed: int = 0
    """Seeds the weights, the data order and the diffusion noise."""
    threads: int = 2
    """torch threads; a resumed run must use the same number to be bit-identical."""
    out: str = "results/il/fast"
    """Run folder: config, fingerprint, log, checkpoint, `best` planner, summary."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        if self.branch not in BRANCHES:
            raise ValueError(f"ILConfig.branch must be one of {sorted(BRANCHES)}, got {self.branch!r}")
        check_positive(
            self,
            integers=("steps", "batch_size", "eval_every", "checkpoint_every", "threads"),
            numbers=("lr",),
            optional=("train_limit", "val_limit"),
        )
        if len(self.betas) != 2 or not all(isinstance(b, (int, float)) and 0 <= b < 1 for b in self.betas):
            raise ValueError(f"ILConfig.betas must be two numbers in [0, 1), got {self.betas!r}")


def make_planner(
    branch: str,
    head: str,
    head_overrides: dict,
    freeze_backbone: bool,
    backbone: str | None = None,
    backbone_kwargs: dict | None = None,
    observation: dict | None = None,
) -> DiffusionPlanner:
    if branch not in BRANCHES:
        raise ValueError(f"unknown branch {branch!r}; known: {sorted(BRANCHES)}")
    base = BRANCHES[branch]
    if backbone is not None:
        base = dataclasses.replace(base, backbone=backbone, backbone_kwargs=dict(backbone_kwargs or {}))
    if observation is not None:
        base = dataclasses.replace(base, observation=dict(observation))
    return DiffusionPlanner(
        dataclasses.replace(base, head=head, head_overrides=dict(head_overrides), freeze_backbone=freeze_backbone)
    )


def train_il(config: ILConfig, overwrite: bool = False) -> dict:
    """Train (or resume, or return the finished summary of) the run in `config.out`; a folder
    holding another config's run is refused unless `overwrite`. The folder is locked meanwhile."""
    with output_lock(config.out):
        return _train_il(config, overwrite)


def _train_il(config: ILConfig, overwrite: bool) -> dict:
    torch.set_num_threads(config.threads)
    out = Path(config.out)
    claim_run(
        out,
        run_fingerprint(
            config,
            scenes=source_fingerprint(open_source(config.scenes, config.train_limit)),
            val_scenes=source_fingerprint(open_source(config.val_scenes, config.val_limit)),
            features=file_digest(config.observation.get("features_path")),
            backbone_init=None
            if config.backbone_init is None
            else file_digest(str(Path(config.backbone_init) / WEIGHTS)),
            init=None if config.init is None else file_digest(str(Path(config.init) / "model.safetensors")),
        ),
        overwrite,
    )
    torch.manual_seed(config.seed)
    planner = make_planner(
        config.branch,
        config.head,
        config.head_overrides,
        config.freeze_backbone,
        config.backbone,
        config.backbone_kwargs,
        config.observation,
    )
    if config.backbone_init is not None:
        load_pretrained(planner.backbone, config.backbone_init, planner.config.backbone, planner.config.backbone_kwargs)
    if config.init is not None:
        planner.load_state_dict(DiffusionPlanner.load(config.init).state_dict())
    loss_module = DiffusionILLoss(planner)
    optimizer = torch.optim.AdamW(
        planner.trainable_parameters(), lr=config.lr, weight_decay=config.weight_decay, betas=tuple(config.betas)
    )
    average = WeightAverage(planner, config.ema_decay) if config.ema_decay else None
    state = TrainingState(out / "checkpoint.pt", planner, optimizer, average, BestCheckpoint(out / "best")).resume()
    start = state.step
    if (finished := finished_summary(out, start, config.steps)) is not None:
        return finished
    write_json(out / "config.json", dataclasses.asdict(config))
    train = demonstrations(scene_cache(config.scenes, config.observation, config.train_limit), config.progress)
    if config.freeze_backbone:  # a frozen backbone's tokens are computed once, not every step
        train.set("backbone_tokens", planner.backbone_tokens(observation_of(train)))
    val = scene_cache(config.val_scenes, config.observation, config.val_limit)
    log = RunLog(out, resume_step=start)
    n = train.batch_size[0]
    per_epoch = max(1, n // config.batch_size)
    started = time.time()
    bar = tqdm(
        range(start, config.steps),
        initial=start,
        total=config.steps,
        desc=f"IL {config.branch}",
        disable=not config.progress,
    )
    for step in bar:
        epoch, within = divmod(step, per_epoch)
        order = np.random.default_rng([config.seed, epoch]).permutation(n)  # data order from (seed, epoch)
        batch = train[torch.as_tensor(order[within * config.batch_size : (within + 1) * config.batch_size])]
        for group in optimizer.param_groups:
            group["lr"] = lr_at(step, config)
        planner.train()
        loss = loss_module(batch, stream_generator(config.seed, "train_noise", step))["loss_diffusion"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(planner.trainable_parameters(), config.grad_clip)
        optimizer.step()
        if average is not None:
            average.update(planner)
        done = state.step = step + 1
        values = {"loss_diffusion": loss.item(), "grad_norm": float(grad_norm), "lr": lr_at(step, config)}
        if done % config.eval_every == 0 or done == config.steps:
            evaluated = state.evaluated()
            metrics = evaluate_planner(evaluated, val)
            values.update({f"val_{k}": v for k, v in metrics.items()})
            state.best.offer(metrics["PDMS"], done, evaluated.save)
            bar.set_postfix(loss=f"{loss.item():.4f}", val_pdms=f"{metrics['PDMS']:.3f}")
        log.log(done, values)
        if done % config.checkpoint_every == 0 or done == config.steps:
            state.save()
    log.close()
    summary = {
        "best_val_pdms": state.best.score,
        "best_step": state.best.step,
        "steps": config.steps,
        "wall_s": time.time() - started,
        "steps_run": config.steps - start,  # the steps wall_s timed: a resumed run's last segment only
    }
    summary["fingerprint"] = read_fingerprint(out)  # what produced this run, in its summary too
    return write_json(out / "summary.json", summary)  # as a reader gets it back: NaN as None
