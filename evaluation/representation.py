"""Representation analyses of the paper's RQ1: linear CKA and PCA-whitened CCA between two
branches' features of the same scenes ([N, d1] and [N, d2], rows paired by scene)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _centered(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"features must be [N, d], got shape {x.shape}")
    return x - x.mean(axis=0, keepdims=True)


def linear_cka(x: np.ndarray, y: np.ndarray) -> float:
    """Linear CKA (Kornblith et al. 2019): ||Y^T X||_F^2 / (||X^T X||_F ||Y^T Y||_F) on centred features;
    invariant to rotations and isotropic scaling, 1 for identical representations."""
    x, y = _centered(x), _centered(y)
    if len(x) != len(y):
        raise ValueError(f"features must pair the same scenes: {len(x)} vs {len(y)} rows")
    cross = np.linalg.norm(y.T @ x) ** 2
    return float(cross / (np.linalg.norm(x.T @ x) * np.linalg.norm(y.T @ y)))


def _whiten(x: np.ndarray, variance: float, ridge: float) -> np.ndarray:
    """PCA to `variance` of the variance, then unit variance per component (ridge for stability)."""
    u, s, _ = np.linalg.svd(x, full_matrices=False)
    explained = np.cumsum(s**2) / np.sum(s**2)
    k = int(np.searchsorted(explained, variance) + 1)
    scores = u[:, :k] * s[:k]
    return scores / np.sqrt(scores.var(axis=0, keepdims=True) + ridge)


@dataclass(frozen=True)
class CCAResult:
    correlations: np.ndarray  # [k] canonical correlations, descending
    dims: tuple[int, int]  # whitened dimensions kept for x and y

    def mean_at(self, k: int) -> float:
        return float(np.mean(self.correlations[:k]))

    def count_above(self, threshold: float = 0.8) -> int:
        return int(np.sum(self.correlations > threshold))

    def aligned_energy(self) -> float:
        """Fraction of the canonical spectrum's energy (sum rho^2 / k)."""
        return float(np.mean(self.correlations**2)) if self.correlations.size else 0.0


def pca_whitened_cca(x: np.ndarray, y: np.ndarray, variance: float = 0.99, ridge: float = 1e-8) -> CCAResult:
    """CCA after PCA-whitening each side to 99 % variance (ridge 1e-8): the singular values of the
    cross-covariance of the whitened, re-orthonormalised scores."""
    x, y = _centered(x), _centered(y)
    if len(x) != len(y):
        raise ValueError(f"features must pair the same scenes: {len(x)} vs {len(y)} rows")
    wx, wy = _whiten(x, variance, ridge), _whiten(y, variance, ridge)
    qx, _ = np.linalg.qr(wx)
    qy, _ = np.linalg.qr(wy)
    rho = np.clip(np.linalg.svd(qx.T @ qy, compute_uv=False), 0.0, 1.0)
    return CCAResult(np.sort(rho)[::-1], (wx.shape[1], wy.shape[1]))
