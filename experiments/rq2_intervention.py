"""The paper's intervention study (its appendix, "Intervention-style evidence from SAE-decomposed
latents"): are the residual factors the Shared--Unique SAE isolates useful for driving? The same
DiT head is trained by imitation on four conditionings built from the SAE latents of the two
branches' decision features (shared only; shared + fast-unique; shared + slow-unique; shared +
both) and scored on the test split, overall and on the complex scenes (family other than
`simple_lane_keep`), with the number of high-score scenes.

Choices the paper leaves open, exposed as arguments:
- the SAE is fitted on the training split's decision features (the level `navplan analyze` uses)
  and applied unchanged to val and test;
- the shared code is the mean of both branches' shared latents (the SAE trains them to be
  interchangeable);
- every variant is one token [z_s, m_f * z_u^fast, m_s * z_u^slow] (latents z-scored on train, the
  excluded groups zeroed), so all four heads have the same architecture and parameter count;
- "high score" is PDMS >= `high_score` (0.9).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from navplan.core.atomic import write_json
from navplan.core.feature_cache import write_features
from navplan.core.fingerprint import start_over_if_foreign
from navplan.core.processes import process_pool
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.analyze import extract
from navplan.evaluation.cli.commands import Command, positive_int, print_json, run_command
from navplan.evaluation.sae import SAEConfig, train_sae
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.imitation import ILConfig, train_il
from navplan.scoring.scorer import score_many

VARIANTS = {  # name: (use the fast branch's unique latent, use the slow branch's)
    "shared_only": (False, False),
    "shared_fast_unique": (True, False),
    "shared_slow_unique": (False, True),
    "shared_both_unique": (True, True),
}
SIMPLE_TAGS = frozenset({"simple_lane_keep"})


def _observations(cache) -> tuple[list, dict[str, np.ndarray]]:
    entries = [cache.get(i) for i in range(len(cache))]
    return entries, stack_observations([e.observation for e in entries])


def latent_tables(
    fast_dir: str, slow_dir: str, splits: tuple[tuple[str, int | None], ...], sae: SAEConfig
) -> list[dict]:
    """Per (split, limit), the first being the training one: scene tokens and the z-scored latents
    (shared, fast-unique, slow-unique) of an SAE fitted on the first."""
    fast, slow = DiffusionPlanner.load(fast_dir), DiffusionPlanner.load(slow_dir)
    tables = []
    for split, limit in splits:
        entries, obs = _observations(scene_cache(split, OBSERVATION, limit))
        tables.append(
            {
                "tokens": [e.token for e in entries],
                "fast": extract(fast, obs)["decision"],
                "slow": extract(slow, obs)["decision"],
            }
        )
    train = tables[0]
    dim = train["fast"].shape[1]
    model, sx, sy = train_sae(
        train["slow"],
        train["fast"],
        replace(sae, shared_dim=min(sae.shared_dim, dim), unique_dim=min(sae.unique_dim, dim)),
    )
    with torch.no_grad():
        for table in tables:
            zsx, zux, zsy, zuy = (
                z.numpy()
                for z in model.latents(
                    torch.as_tensor(sx(table["slow"]), dtype=torch.float32),
                    torch.as_tensor(sy(table["fast"]), dtype=torch.float32),
                )
            )
            table.update({"shared": (zsx + zsy) / 2, "fast_unique": zuy, "slow_unique": zux})
    for key in ("shared", "fast_unique", "slow_unique"):  # z-score with the training split's statistics
        mean, std = train[key].mean(0), train[key].std(0) + 1e-6
        for table in tables:
            table[key] = (table[key] - mean) / std
    return tables


def conditioning(table: dict, use_fast: bool, use_slow: bool) -> np.ndarray:
    """One token per scene: [N, 1, shared + 2 * unique], the excluded unique groups zeroed."""
    parts = [table["shared"], table["fast_unique"] * float(use_fast), table["slow_unique"] * float(use_slow)]
    return np.concatenate(parts, axis=1)[:, None, :].astype(np.float32)


def _train_and_score(args: tuple) -> dict:
    name, features_path, dim, splits, il_steps, head_overrides, seed, out, high_score = args
    (train, train_limit), (val, val_limit), (test, test_limit) = splits
    observation = {"features_path": features_path}
    folder = Path(out) / name
    summary = start_over_if_foreign(
        train_il,
        ILConfig(
            branch="slow",
            backbone="cached",
            backbone_kwargs={"dim": dim},
            observation=observation,
            head_overrides=head_overrides,
            freeze_backbone=True,
            scenes=train,
            train_limit=train_limit,
            val_scenes=val,
            val_limit=val_limit,
            steps=il_steps,
            eval_every=max(1, il_steps // 2),
            seed=seed,
            threads=1,
            out=str(folder),
            progress=False,
        ),
    )
    planner = DiffusionPlanner.load(folder / "best")
    entries, obs = _observations(scene_cache(test, observation, test_limit))
    plans = planner.plan_in_batches(obs)
    pdms = np.array(
        [r.PDMS[0] for r in score_many([(e.cache, p[None]) for e, p in zip(entries, plans, strict=False)], "v1")]
    )
    complex_ = np.array([e.cache.scene.tags[0] not in SIMPLE_TAGS for e in entries])  # the first tag is the family
    return {
        "variant": name,
        "PDMS": float(pdms.mean()),
        "PDMS_complex": float(pdms[complex_].mean()) if complex_.any() else float("nan"),
        "high_score_complex": int(np.sum(pdms[complex_] >= high_score)),
        "complex_scenes": int(complex_.sum()),
        "val_PDMS": summary["best_val_pdms"],
        "train_wall_s": round(summary["wall_s"], 1),
    }


def run_intervention(
    fast_dir: str,
    slow_dir: str,
    out: str = "results/intervention",
    train: str = "synthetic-train",
    val: str = "synthetic-val",
    test: str = "synthetic-test",
    limits: tuple = (None, None, None),
    il_steps: int = 600,
    head_overrides: dict | None = None,
    sae: SAEConfig = SAEConfig(),
    seed: int = 0,
    workers: int = 2,
    high_score: float = 0.9,
) -> dict:
    """Train the four heads (in `workers` processes) and write `intervention.json` in `out`."""
    splits = ((train, limits[0]), (val, limits[1]), (test, limits[2]))
    tables = latent_tables(fast_dir, slow_dir, splits, sae)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    jobs = []
    for name, (use_fast, use_slow) in VARIANTS.items():
        rows = {}  # token -> its conditioning (a split given twice is written once)
        for table in tables:
            rows.update(zip(table["tokens"], conditioning(table, use_fast, use_slow), strict=False))
        features = np.stack(list(rows.values()))
        write_features(folder / f"{name}.npz", list(rows), features)
        jobs.append(
            (
                name,
                str(folder / f"{name}.npz"),
                features.shape[-1],
                splits,
                il_steps,
                dict(head_overrides or {}),
                seed,
                out,
                high_score,
            )
        )
    if workers > 1:
        with process_pool(workers) as pool:
            rows = list(pool.map(_train_and_score, jobs))
    else:
        rows = [_train_and_score(job) for job in jobs]
    result = {
        "rows": rows,
        "high_score": high_score,
        "sae": {"shared_dim": sae.shared_dim, "unique_dim": sae.unique_dim, "epochs": sae.epochs},
        "il_steps": il_steps,
        "test_scenes": len(tables[2]["tokens"]),
    }
    write_json(folder / "intervention.json", result)
    return result


def _arguments(parser) -> None:
    parser.add_argument("fast", help="saved fast planner folder")
    parser.add_argument("slow", help="saved slow planner folder")
    parser.add_argument("--out", default="results/intervention")
    parser.add_argument("--il-steps", type=positive_int, default=200, help="IL steps of each of the four heads")
    parser.add_argument("--workers", type=positive_int, default=2)


def _run(args) -> int:
    for row in run_intervention(args.fast, args.slow, args.out, il_steps=args.il_steps, workers=args.workers)["rows"]:
        print_json(row)
    return 0


COMMAND = Command(
    "the intervention study: IL heads on SAE latents of both branches (shared / + unique)", _arguments, _run
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.rq2_intervention")


if __name__ == "__main__":
    sys.exit(main())
