"""What imitation and RL training share, written once: the seed of every random stream, the weight
average (EMA) that is evaluated and saved instead of the raw weights, the best checkpoint chosen on
validation, and the checkpoint a killed run resumes from."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from navplan.policies.checkpoint import load_checkpoint, save_checkpoint

SEED_STREAMS = {
    "train_noise": 1_000_003,  # IL's diffusion noise per step; the actor's chains per call; env resets
    "bc_reference": 7_000_003,  # the frozen IL policy's BC chains per RL step
    "awr_noise": 9_000_011,  # DAWR's regression noise per RL step
    "il_anchor": 11_000_027,  # the IL anchor's batch and noise per RL step
    "plan_anchor": 13_000_027,  # the trust-region scenes per RL step
}
"""Each random stream of a run is seeded from (run seed, stream, index), so a resumed run draws what an
uninterrupted one would; the index (step, call, reset) tells the draws of one stream apart."""


def stream_seed(seed: int, stream: str, index: int) -> int:
    return seed * SEED_STREAMS[stream] + index


def stream_generator(seed: int, stream: str, index: int) -> torch.Generator:
    """A generator for one draw of a stream (`stream_seed`)."""
    return torch.Generator().manual_seed(stream_seed(seed, stream, index))


class WeightAverage:
    """Polyak averaging (EMA) of a module's parameters, w <- decay w + (1 - decay) p after each step;
    buffers (batch-norm statistics) are taken as trained."""

    def __init__(self, module: nn.Module, decay: float):
        self.decay = decay
        self.names = [name for name, _ in module.named_parameters()]
        self.weights = [p.detach().clone() for p in module.parameters()]

    @torch.no_grad()
    def update(self, module: nn.Module) -> None:
        for average, parameter in zip(self.weights, module.parameters(), strict=True):
            average.mul_(self.decay).add_(parameter.detach(), alpha=1 - self.decay)

    @torch.no_grad()
    def applied_to(self, module: nn.Module) -> nn.Module:
        """A copy of `module` holding the averaged weights."""
        averaged = copy.deepcopy(module)
        for parameter, average in zip(averaged.parameters(), self.weights, strict=True):
            parameter.copy_(average)
        return averaged

    def of(self, module: nn.Module, parameter: nn.Parameter) -> torch.Tensor:
        """The averaged value of one of `module`'s parameters."""
        index = next(i for i, p in enumerate(module.parameters()) if p is parameter)
        return self.weights[index]

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The averaged weights by parameter name, as a module's state dict names them."""
        return dict(zip(self.names, self.weights, strict=True))

    def load_state_dict(self, state: dict[str, torch.Tensor] | list[torch.Tensor]) -> None:
        """By name (a list: an IL checkpoint written before the names, in parameter order)."""
        weights = state if isinstance(state, list) else [state[name] for name in self.names]
        self.weights = [w.clone() for w in weights]


@dataclass
class BestCheckpoint:
    """The evaluation with the highest validation score so far, exported to `folder` when it improves."""

    folder: Path
    score: float = -1.0
    step: int = -1

    def offer(self, score: float, step: int, export: Callable[[Path], None]) -> bool:
        if not score > self.score:  # a NaN score is never the best
            return False
        self.score, self.step = score, step
        export(self.folder)
        return True

    def state(self) -> dict:
        return {"PDMS": self.score, "step": self.step}  # the checkpoint's key, as runs have always written it


@dataclass
class TrainingState:
    """What a checkpoint holds: the trained module, its optimizer, the weight average, the step and
    the best evaluation; `resume` reloads them from `path` when a checkpoint is there."""

    path: Path
    module: nn.Module
    optimizer: torch.optim.Optimizer
    average: WeightAverage | None
    best: BestCheckpoint
    step: int = 0

    def resume(self) -> TrainingState:
        state = load_checkpoint(self.path)
        if state is not None:
            self.module.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
            if self.average is not None and state.get("ema") is not None:
                self.average.load_state_dict(state["ema"])
            self.step = state["step"]
            self.best.score, self.best.step = state["best"]["PDMS"], state["best"]["step"]
        return self

    def save(self) -> None:
        save_checkpoint(
            self.path,
            {
                "model": self.module.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "ema": None if self.average is None else self.average.state_dict(),
                "step": self.step,
                "best": self.best.state(),
            },
        )

    def evaluated(self) -> nn.Module:
        """What is scored on validation and exported: the averaged weights where there are any."""
        return self.module if self.average is None else self.average.applied_to(self.module)


def lr_at(step: int, config) -> float:
    """Linear warm-up to `lr`, then cosine decay to `min_lr` at `steps`."""
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
    return config.min_lr + 0.5 * (config.lr - config.min_lr) * (1 + math.cos(math.pi * min(1.0, progress)))
