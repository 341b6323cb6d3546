"""Plots as PNG files (matplotlib, Agg): BEV case galleries, the DualDrive trade-off, CKA bars,
CCA spectra, and a t-SNE of features coloured by the winning branch. Each function writes one
file atomically and returns its path."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from navplan.core.atomic import atomic_path  # noqa: E402
from navplan.envs.rendering import PLAN_COLOURS, drawn_plan, render_scene  # noqa: E402
from navplan.scoring.cache import ScoringCache  # noqa: E402
from navplan.scoring.scorer import score  # noqa: E402

PIXELS, METERS_PER_PIXEL = 320, 0.3


def _save(figure, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        figure.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    plt.close(figure)
    return path


def case_gallery(cases: Sequence[dict], path: str | Path, columns: int = 4, version: str = "v1") -> Path:
    """cases: {"cache": ScoringCache, "plans": {label: [8, 3]}, "title": str}. Each plan is drawn by
    the renderer with its rollout, in its own colour (none red-light red), the human future as rings
    over the plans, and each panel's legend names every plan's PDMS (EPDMS for v2)."""
    rows = int(np.ceil(len(cases) / columns))
    figure, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.2 * rows), squeeze=False)
    name = "PDMS" if version == "v1" else "EPDMS"
    for ax, case in zip(axes.ravel(), cases, strict=False):
        cache: ScoringCache = case["cache"]
        drawn = [
            drawn_plan(label, np.asarray(plan), score(cache, np.asarray(plan)[None], version))
            for label, plan in case["plans"].items()
        ]
        ax.imshow(render_scene(cache, drawn, pixels=PIXELS, meters_per_pixel=METERS_PER_PIXEL, legend=False))
        for colour, plan in zip(PLAN_COLOURS, drawn, strict=False):
            ax.plot([], [], "o-", color=np.array(colour) / 255, label=f"{plan.label}: {name} {plan.score:.3f}")
        ax.legend(fontsize=6, loc="lower left", framealpha=0.8)
        ax.set_title(case.get("title", cache.scene.token), fontsize=8)
        ax.axis("off")
    for ax in axes.ravel()[len(cases) :]:
        ax.axis("off")
    return _save(figure, path)


def dualdrive_tradeoff(
    fast_share: Sequence[float], pdms: Sequence[float], latency_ms: Sequence[float], path: str | Path
) -> Path:
    figure, left = plt.subplots(figsize=(5.5, 3.5))
    left.plot(fast_share, 100 * np.asarray(pdms), "o-", color="tab:blue")
    left.set_xlabel("fast-path share")
    left.set_ylabel("PDMS (%)", color="tab:blue")
    right = left.twinx()
    right.plot(fast_share, latency_ms, "s--", color="tab:orange")
    right.set_ylabel("mean latency (ms)", color="tab:orange")
    left.set_title("DualDrive: accuracy vs compute")
    return _save(figure, path)


def cka_bars(values: dict[str, float], path: str | Path) -> Path:
    figure, ax = plt.subplots(figsize=(1.2 * len(values) + 2, 3.2))
    ax.bar(list(values), list(values.values()), color="tab:blue")
    ax.set_ylim(0, 1)
    ax.set_ylabel("linear CKA")
    return _save(figure, path)


def cca_spectra(spectra: dict[str, np.ndarray], path: str | Path) -> Path:
    figure, ax = plt.subplots(figsize=(5, 3.2))
    for label, rho in spectra.items():
        ax.plot(np.arange(1, len(rho) + 1), rho, label=label)
    ax.axhline(0.8, color="grey", linewidth=0.8, linestyle=":")
    ax.set_xlabel("canonical component")
    ax.set_ylabel("correlation")
    ax.legend()
    return _save(figure, path)


def tsne_by_winner(features: np.ndarray, winner: np.ndarray, path: str | Path, seed: int = 0) -> Path:
    from sklearn.manifold import TSNE

    perplexity = float(min(30, max(2, (len(features) - 1) // 3)))
    embedded = TSNE(2, perplexity=perplexity, random_state=seed, init="pca").fit_transform(
        np.asarray(features, dtype=np.float64)
    )
    figure, ax = plt.subplots(figsize=(4.5, 4))
    for value, label, colour in ((True, "slow better", "tab:orange"), (False, "fast better", "tab:blue")):
        mask = np.asarray(winner) == value
        ax.scatter(embedded[mask, 0], embedded[mask, 1], s=6, c=colour, label=label)
    ax.legend(fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    return _save(figure, path)
