"""Representation analyses of the paper's RQ1: linear CKA and PCA-whitened CCA between two
branches' features of the same scenes ([N, d1] and [N, d2], rows paired by scene), the paper's
original-space aligned energy, and a permutation null for each statistic.

All of them are biased upwards when N is not large against the features' dimensions (two
independent 50-dimensional sets at N = 120 give a CCA mean@10 far above zero: see
`experiments.rq1_null`), so a value means little without the null beside it: the same statistic
after the pairing of scenes is shuffled."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

ALIGNED_RHO = 0.8  # the paper's tau: canonical directions with rho above it count as aligned


def _centered(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"features must be [N, d], got shape {x.shape}")
    return x - x.mean(axis=0, keepdims=True)


def _paired(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = _centered(x), _centered(y)
    if len(x) != len(y):
        raise ValueError(f"features must pair the same scenes: {len(x)} vs {len(y)} rows")
    return x, y


def linear_cka(x: np.ndarray, y: np.ndarray) -> float:
    """Linear CKA (Kornblith et al. 2019): ||Y^T X||_F^2 / (||X^T X||_F ||Y^T Y||_F) on centred features;
    invariant to rotations and isotropic scaling, 1 for identical representations."""
    x, y = _paired(x, y)
    cross = np.linalg.norm(y.T @ x) ** 2
    return float(cross / (np.linalg.norm(x.T @ x) * np.linalg.norm(y.T @ y)))


def _whiten(x: np.ndarray, variance: float, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """PCA to `variance` of the variance, then unit variance per component (ridge for stability):
    (whitened scores [N, k], the map W [d, k] with scores = x @ W)."""
    _, s, vt = np.linalg.svd(x, full_matrices=False)
    explained = np.cumsum(s**2) / np.sum(s**2)
    k = int(np.searchsorted(explained, variance) + 1)
    scale = np.sqrt((s[:k] ** 2) / len(x) + ridge)  # each component's std, as scores.var() gives it
    transform = vt[:k].T / scale
    return x @ transform, transform


@dataclass(frozen=True)
class CCAResult:
    correlations: np.ndarray  # [k] canonical correlations, descending
    dims: tuple[int, int]  # whitened dimensions kept for x and y
    x_directions: np.ndarray  # [dx, k] canonical directions in x's centred coordinates, in rho order
    y_directions: np.ndarray  # [dy, k]

    def mean_at(self, k: int) -> float:
        return float(np.mean(self.correlations[:k]))

    def count_above(self, threshold: float = ALIGNED_RHO) -> int:
        return int(np.sum(self.correlations > threshold))


def aligned_energy(
    features: np.ndarray, directions: np.ndarray, correlations: np.ndarray, tau: float = ALIGNED_RHO
) -> float:
    """The paper's Frac^align(tau): the share of the centred features' energy ||X||_F^2 that lies in
    the span of the canonical directions with rho > tau (mapped back to the original coordinates,
    then orthonormalised); 0 when no direction is that aligned."""
    return _energy_share(_centered(features), directions[:, correlations > tau])


def _energy_share(x: np.ndarray, chosen: np.ndarray) -> float:
    if chosen.shape[1] == 0:
        return 0.0
    basis, _ = np.linalg.qr(chosen)
    return float(np.linalg.norm(x @ basis) ** 2 / np.linalg.norm(x) ** 2)


def _cca_bases(
    x: np.ndarray, y: np.ndarray, variance: float, ridge: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(qx [N, kx], qy [N, ky], mx [dx, kx], my [dy, ky]): orthonormal bases of the whitened scores
    and the maps from the centred features to them (qx = x @ mx)."""
    wx, tx = _whiten(x, variance, ridge)
    wy, ty = _whiten(y, variance, ridge)
    qx, rx = np.linalg.qr(wx)
    qy, ry = np.linalg.qr(wy)
    return qx, qy, tx @ np.linalg.inv(rx), ty @ np.linalg.inv(ry)


def pca_whitened_cca(x: np.ndarray, y: np.ndarray, variance: float = 0.99, ridge: float = 1e-8) -> CCAResult:
    """CCA after PCA-whitening each side to 99 % variance (ridge 1e-8): the singular values of the
    cross-covariance of the whitened, re-orthonormalised scores, with the canonical directions."""
    x, y = _paired(x, y)
    qx, qy, mx, my = _cca_bases(x, y, variance, ridge)
    a, rho, bt = np.linalg.svd(qx.T @ qy, full_matrices=False)
    return CCAResult(np.clip(rho, 0.0, 1.0), (qx.shape[1], qy.shape[1]), mx @ a, my @ bt.T)


@dataclass(frozen=True)
class NullTest:
    """A statistic beside its permutation null: the same statistic on `permutations` shuffled pairings."""

    value: float
    null_mean: float
    null_p95: float
    p_value: float  # (1 + #null >= value) / (1 + permutations)
    permutations: int

    def as_dict(self) -> dict:
        return asdict(self)


def _null_test(value: float, null: np.ndarray) -> NullTest:
    return NullTest(
        float(value),
        float(np.mean(null)),
        float(np.quantile(null, 0.95)),
        float((1 + np.sum(null >= value - 1e-12)) / (1 + len(null))),
        len(null),
    )


def permutation_null(
    x: np.ndarray,
    y: np.ndarray,
    permutations: int = 200,
    seed: int = 0,
    variance: float = 0.99,
    ridge: float = 1e-8,
    mean_at: int = 10,
) -> dict[str, NullTest]:
    """CKA, CCA mean@`mean_at`, the count of rho > 0.8 and both sides' aligned energy, each against
    its value on shuffled pairings of the rows (the scenes). Shuffling y's rows leaves y's own PCA
    and whitening as they are, so the null reuses them: CKA through the Gram matrices, CCA through
    the whitened bases (the same statistics as recomputing on the shuffled pairs)."""
    x, y = _paired(x, y)
    rng = np.random.default_rng(seed)
    orders = [np.arange(len(y))] + [rng.permutation(len(y)) for _ in range(permutations)]
    gram_x, gram_y = x @ x.T, y @ y.T
    scale = np.linalg.norm(gram_x) * np.linalg.norm(gram_y)
    cka = np.array([np.sum(gram_x * gram_y[o][:, o]) / scale for o in orders])
    qx, qy, mx, my = _cca_bases(x, y, variance, ridge)
    stats = []
    for o in orders:  # y's rows shuffled: its canonical directions follow the same rows
        a, rho, bt = np.linalg.svd(qx.T @ qy[o], full_matrices=False)
        rho = np.clip(rho, 0.0, 1.0)
        aligned = rho > ALIGNED_RHO
        stats.append(
            (
                np.mean(rho[:mean_at]),
                np.sum(aligned),
                _energy_share(x, mx @ a[:, aligned]),
                _energy_share(y, my @ bt.T[:, aligned]),
            )
        )
    stats = np.array(stats, dtype=np.float64)
    names = (f"cca_mean@{mean_at}", f"cca_count_above_{ALIGNED_RHO}", "aligned_energy_x", "aligned_energy_y")
    return {
        "cka": _null_test(cka[0], cka[1:]),
        **{name: _null_test(stats[0, i], stats[1:, i]) for i, name in enumerate(names)},
    }
