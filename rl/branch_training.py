"""How the benches train a branch's planner (`make bench-rl`, the backbone controls): the pretraining
budget every branch gets, IL from it with the branch's freezing rule, the splits replaced by their scene
stores, a finished run's pace, and the speed-scale control's grid and easing."""

from __future__ import annotations

import shutil

from navplan.rl.imitation import ILConfig
from navplan.rl.pretrain import PretrainConfig

SCALE_GRID = tuple(round(0.6 + 0.025 * i, 3) for i in range(21))  # 0.6 ... 1.1
EASING = 2.0  # m/s^2: the recipe's easing of a speed scale (`speed_decel_limit`)

VAL_SCENES = 120  # the val scenes every arm is chosen on


def training_configs(
    folder: str,
    branch: str,
    seed: int,
    pretrain_steps: int,
    il_steps: int,
    backbone: str | None = None,
    threads: int = 1,
    stores: dict[str, str] | None = None,
) -> tuple[PretrainConfig, ILConfig]:
    """How the bench trains a planner of `branch`'s kind (its observation and freezing rule): the
    common pretraining budget, then IL from it, into `folder`/pretrain and `folder`/il; `stores`
    (split name: store) replaces the splits it reads; `backbone` replaces the branch's (a control
    planner, `backbone_controls`)."""
    stores = stores or {}
    train, val = stores.get("synthetic-train", "synthetic-train"), stores.get("synthetic-val", "synthetic-val")
    pretrain = PretrainConfig(
        branch=branch,
        scenes=train,
        backbone=backbone,
        seed=seed,
        steps=pretrain_steps,
        batch_size=32,
        out=f"{folder}/pretrain",
        progress=False,
        threads=threads,
    )
    il = ILConfig(
        branch=branch,
        backbone=backbone,
        seed=seed,
        steps=il_steps,
        freeze_backbone=branch == "slow",
        backbone_init=pretrain.out,
        scenes=train,
        val_scenes=val,
        val_limit=VAL_SCENES,
        eval_every=250,
        out=f"{folder}/il",
        progress=False,
        threads=threads,
    )
    return pretrain, il


def stored(spec: str, stores: dict[str, str]) -> str:
    """`spec` with each split name (of `a+b` too) replaced by its store."""
    return "+".join(stores.get(part, part) for part in spec.split("+"))


def seconds_per_step(summary: dict, steps: int) -> float:
    """A finished IL or RL run's pace: its `wall_s` timed only the `steps_run` of its last segment
    when it was resumed (older summaries: all `steps`)."""
    return summary["wall_s"] / max(1, summary.get("steps_run", steps))


def reuse_il_run(source: str, config: ILConfig) -> None:
    """Copy a finished IL run in; `train_il` then returns it only if its fingerprint is this bench's
    settings (thread counts may differ), else refuses it by name."""
    shutil.copytree(source, config.out, ignore=shutil.ignore_patterns("tensorboard"))
