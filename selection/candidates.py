"""Candidates along the style axis between two plans: tau_alpha = alpha tau_a + (1 - alpha) tau_b
for alpha in {0.1, ..., 0.9} plus both endpoints, headings interpolated on the circle."""

from __future__ import annotations

import numpy as np

from navplan.data.geometry import wrap_angle

ALPHAS = tuple(round(0.1 * k, 1) for k in range(1, 10))


def candidate_alphas(alphas=ALPHAS) -> np.ndarray:
    """[C] weights of plan a: 1 (plan a), the interpolations from near a to near b, 0 (plan b)."""
    return np.array([1.0, *sorted(alphas, reverse=True), 0.0])


def interpolate(plan_a: np.ndarray, plan_b: np.ndarray, alphas=ALPHAS) -> np.ndarray:
    """[..., 8, 3] x 2 -> [..., C, 8, 3] with C = len(alphas) + 2 (endpoints included, a first)."""
    a, b = np.asarray(plan_a, dtype=np.float64), np.asarray(plan_b, dtype=np.float64)
    if a.shape != b.shape or a.shape[-2:] != (8, 3):
        raise ValueError(f"plans must share a shape [..., 8, 3], got {a.shape} and {b.shape}")
    w = candidate_alphas(alphas)
    shape = (1,) * (a.ndim - 2) + (len(w), 1)
    w = w.reshape(shape)
    a, b = a[..., None, :, :], b[..., None, :, :]
    out = w[..., None] * a + (1 - w[..., None]) * b
    out[..., 2] = wrap_angle(b[..., 2] + w * wrap_angle(a[..., 2] - b[..., 2]))
    return out
