"""Paired comparisons of two planners' per-scene scores on the same scenes: the mean difference
with a percentile bootstrap confidence interval over scenes, and the share of an oracle's gap that
a method closes. Pairing matters: the scene-to-scene spread of PDMS is far larger than most gaps
between planners, and it cancels in the per-scene differences."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

RESAMPLES = 10_000


@dataclass(frozen=True)
class PairedDifference:
    """mean(a - b) over the scenes with its bootstrap interval; `p_not_above` is the share of
    resamples where the difference is <= 0 (a one-sided bootstrap p-value for a > b)."""

    mean: float
    low: float
    high: float
    p_not_above: float
    scenes: int
    resamples: int
    level: float

    def as_dict(self) -> dict:
        return asdict(self)


def seed_spread(values) -> float:
    """The sample standard deviation over seeds (training runs), 0 for one run: the spread every
    multi-seed table reports beside its mean, and twice of which a claimed gain must clear."""
    values = np.asarray(values, dtype=np.float64)
    return float(values.std(ddof=1)) if values.size > 1 else 0.0


def _check_pairs(*scores: np.ndarray) -> list[np.ndarray]:
    arrays = [np.asarray(s, dtype=np.float64) for s in scores]
    if any(a.ndim != 1 for a in arrays) or len({len(a) for a in arrays}) != 1:
        raise ValueError(
            f"paired scores must be 1-D arrays over the same scenes, got shapes {[a.shape for a in arrays]}"
        )
    if len(arrays[0]) < 2:
        raise ValueError("a paired bootstrap needs at least 2 scenes")
    if any(not np.all(np.isfinite(a)) for a in arrays):
        raise ValueError("paired scores must be finite (drop the invalid scenes first)")
    return arrays


def _resample_means(columns: list[np.ndarray], resamples: int, seed: int, chunk: int = 1000) -> np.ndarray:
    """[resamples, len(columns)] means of each column over the same resampled scenes."""
    n = len(columns[0])
    stacked = np.stack(columns, axis=1)
    rng = np.random.default_rng(seed)
    out = np.empty((resamples, len(columns)))
    for start in range(0, resamples, chunk):
        rows = rng.integers(0, n, (min(chunk, resamples - start), n))
        out[start : start + len(rows)] = stacked[rows].mean(axis=1)
    return out


def paired_bootstrap(
    a: np.ndarray, b: np.ndarray, resamples: int = RESAMPLES, seed: int = 0, level: float = 0.95
) -> PairedDifference:
    """mean(a - b) over paired scenes with its percentile bootstrap interval at `level`."""
    a, b = _check_pairs(a, b)
    difference = a - b
    means = _resample_means([difference], resamples, seed)[:, 0]
    tail = (1 - level) / 2
    low, high = np.quantile(means, [tail, 1 - tail])
    return PairedDifference(
        float(difference.mean()), float(low), float(high), float(np.mean(means <= 0)), len(a), resamples, level
    )


def gap_closed(
    method: np.ndarray,
    reference: np.ndarray,
    oracle: np.ndarray,
    resamples: int = RESAMPLES,
    seed: int = 0,
    level: float = 0.95,
) -> dict:
    """How much of the oracle's gain over the reference a method recovers, (method - reference) /
    (oracle - reference) in mean score, with a bootstrap interval over the same resampled scenes."""
    method, reference, oracle = _check_pairs(method, reference, oracle)
    gap = oracle.mean() - reference.mean()
    if gap <= 0:
        raise ValueError("the oracle is not above the reference: there is no gap to close")
    means = _resample_means([method - reference, oracle - reference], resamples, seed)
    ratios = means[:, 0] / np.where(means[:, 1] > 0, means[:, 1], np.nan)
    tail = (1 - level) / 2
    low, high = np.nanquantile(ratios, [tail, 1 - tail])
    return {
        "share": float((method.mean() - reference.mean()) / gap),
        "low": float(low),
        "high": float(high),
        "scenes": len(method),
        "resamples": resamples,
        "level": level,
    }


def gap_closed_if_any(
    method: np.ndarray, reference: np.ndarray, oracle: np.ndarray, resamples: int = RESAMPLES, seed: int = 0
) -> dict | None:
    """`gap_closed`, or None where the oracle is not above the reference on average (a single
    planner outside the oracle's set may beat it): there is then no gap to close."""
    if np.mean(oracle) <= np.mean(reference):
        return None
    return gap_closed(method, reference, oracle, resamples, seed)
