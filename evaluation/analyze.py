"""`navplan analyze`: the paper's RQ1 analyses for two saved planners on one split: features at the
backbone and decision levels, linear CKA and PCA-whitened CCA each beside its permutation null, the
paper's aligned energy, the Shared--Unique SAE (decision level) fitted on 80 % of the scenes and
scored on the held-out rest, with its shuffled-pair control, per-scene winners and decisive wins;
JSON plus CKA / CCA / t-SNE plots in the output folder.

Both similarity statistics are biased upwards at small N; use N >= 1,200 scenes (e.g.
`--scenes synthetic-test`) and read each value against its null."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from navplan.core.atomic import write_json
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation import plots
from navplan.evaluation.behavior import decisive_wins
from navplan.evaluation.representation import pca_whitened_cca, permutation_null
from navplan.evaluation.sae import (
    SAEConfig,
    held_out_split,
    reconstruction_r2,
    sae_metrics,
    shuffled_control,
    sweep,
    train_sae,
)
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.scoring.scorer import score_many

NULL_NAMES = {"aligned_energy_x": "cca_aligned_energy_fast", "aligned_energy_y": "cca_aligned_energy_slow"}
"""`permutation_null`'s names for x and y -> the branches' names in `analysis.json`."""


def extract(planner: DiffusionPlanner, obs: dict, batch: int = 64) -> dict[str, np.ndarray]:
    """Backbone [N, d] and flattened decision [N, 8 * 512] features, plus the plans [N, 8, 3]."""
    parts = {"backbone": [], "decision": [], "plans": []}
    for i in range(0, len(obs["ego_status"]), batch):
        chunk = {k: v[i : i + batch] for k, v in obs.items()}
        features = planner.features(chunk)
        parts["backbone"].append(features["backbone"])
        parts["decision"].append(features["decision"].reshape(len(features["decision"]), -1))
        parts["plans"].append(features["plans"])
    return {k: np.concatenate(v) for k, v in parts.items()}


def run_analysis(
    fast_dir: str,
    slow_dir: str,
    split: str = "synthetic-val",
    out: str = "results/analysis",
    limit: int | None = None,
    sae: SAEConfig = SAEConfig(),
    threads: int = 2,
    sae_sweep: bool = False,
    permutations: int = 200,
) -> dict:
    torch.set_num_threads(threads)
    cache = scene_cache(split, OBSERVATION, limit)
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    fast, slow = extract(DiffusionPlanner.load(fast_dir), obs), extract(DiffusionPlanner.load(slow_dir), obs)
    pdms = {
        name: np.array(
            [r.PDMS[0] for r in score_many([(e.cache, p[None]) for e, p in zip(entries, f["plans"], strict=False)])]
        )
        for name, f in (("fast", fast), ("slow", slow))
    }
    result: dict = {"split": split, "scenes": len(entries), "pdms": {k: float(v.mean()) for k, v in pdms.items()}}
    spectra = {}
    for level in ("backbone", "decision"):
        cca = pca_whitened_cca(fast[level], slow[level])  # the spectrum and the kept dimensions
        spectra[level] = cca.correlations
        # each statistic is its null test's observed value (x is the fast branch, y the slow)
        null = {
            NULL_NAMES.get(name, name): test
            for name, test in permutation_null(fast[level], slow[level], permutations, sae.seed).items()
        }
        result[level] = {
            **{name: test.value for name, test in null.items()},
            "cca_dims": list(cca.dims),
            "null": {name: test.as_dict() for name, test in null.items()},
        }
        result[level]["cca_count_above_0.8"] = int(result[level]["cca_count_above_0.8"])
    config = replace(
        sae,
        shared_dim=min(sae.shared_dim, fast["decision"].shape[1]),
        unique_dim=min(sae.unique_dim, fast["decision"].shape[1]),
    )
    fit, held_out = held_out_split(len(entries), seed=config.seed)
    x, y = slow["decision"], fast["decision"]
    model, sx, sy = train_sae(x[fit], y[fit], config)
    metrics = sae_metrics(model, sx, sy, x[held_out], y[held_out])
    control = shuffled_control(x, y, config, fit, held_out)
    result["sae_decision"] = {
        **{k: v for k, v in metrics.items() if k != "attribution"},
        "attribution": metrics["attribution"],
        "shuffled_cka_shared": control["cka_shared"],
        "shuffled_cka_original": control["cka_original"],
        "fit_scenes": len(fit),
        "held_out_scenes": len(held_out),
        "fit_r2_full_x": reconstruction_r2(model, sx, sy, x[fit], y[fit])["r2_full_x"],
    }
    if sae_sweep:  # the paper's sweep over use_raw_mse x cross_weight, same features
        Path(out).mkdir(parents=True, exist_ok=True)
        write_json(Path(out) / "sae_sweep.json", sweep(x, y, config, fit=fit, held_out=held_out), default=float)
    result["wins"] = {str(tau): decisive_wins(pdms["slow"][None], pdms["fast"][None], tau) for tau in (0.2, 0.5, 0.9)}
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    plots.cka_bars({level: result[level]["cka"] for level in ("backbone", "decision")}, folder / "cka.png")
    plots.cca_spectra(spectra, folder / "cca.png")
    plots.tsne_by_winner(fast["decision"], pdms["slow"] > pdms["fast"], folder / "tsne_decision.png")
    write_json(folder / "analysis.json", result, default=float)
    return result
