"""Velocity and curvature profiles fitted to reference poses (NAVSIM `batch_lqr_utils`).

Two regularised least-squares problems, batched over plans.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from navplan.envs.constants import (
    LQR_CURVATURE_RATE_PENALTY,
    LQR_INITIAL_CURVATURE_PENALTY,
    LQR_JERK_PENALTY,
    SIM_DT,
)
from navplan.envs.geometry import wrap_angle


@lru_cache(maxsize=4)
def _jerk_regulariser(m: int) -> np.ndarray:
    """R^T R for R = [0 | D], D the (M-2) x (M-1) first difference: penalises jerk, not v0."""
    banded = np.zeros((m - 2, m - 1))
    eye = np.eye(m - 2)
    banded[:, 1:] = eye
    banded[:, :-1] = -eye
    r = np.block([np.zeros((m - 2, 1)), banded])
    return r.T @ r


@lru_cache(maxsize=4)
def _velocity_solver(m: int, dt: float) -> np.ndarray:
    """(C^T C + lambda R^T R)^-1 C^T for the velocity fit: C[i, 0] = dt, C[i, j] = dt^2 for 1 <= j <= i."""
    c = np.tril(np.full((m, m), dt**2))
    c[:, 0] = dt
    normal = c.T @ c + LQR_JERK_PENALTY * _jerk_regulariser(m)
    return np.linalg.solve(normal, c.T)


def fit_profiles(poses: np.ndarray, dt: float = SIM_DT) -> tuple[np.ndarray, np.ndarray]:
    """Reference poses [K, M+1, 3] -> (velocity [K, M], curvature [K, M])."""
    k = poses.shape[0]
    diffs = np.diff(poses, axis=1)
    xy = diffs[..., :2]
    dh = wrap_angle(diffs[..., 2])
    m = xy.shape[1]

    # Each displacement is (cos h_i, sin h_i) times a heading-free row of C, so A^T A = C^T C
    # (cos^2 + sin^2 = 1) is one constant matrix and only A^T y depends on the plan.
    headings = poses[:, :-1, 2]
    along = np.cos(headings) * xy[..., 0] + np.sin(headings) * xy[..., 1]  # [K, M]
    solution = (along[:, None, :] * _velocity_solver(m, dt)[None]).sum(axis=-1)  # row by row: batch-independent
    velocity = _integrate(solution[:, 0], solution[:, 1:], dt)

    a = np.repeat(np.tri(m)[None], k, axis=0)
    a[:, :, 0] = velocity * dt
    a[:, 1:, 1:] *= (velocity * dt**2)[:, None, 1:].transpose(0, 2, 1)
    q = LQR_CURVATURE_RATE_PENALTY * np.eye(m)
    q[0, 0] = LQR_INITIAL_CURVATURE_PENALTY
    a_t = a.transpose(0, 2, 1)
    solution = _solve(a_t @ a + q, np.einsum("bij,bj->bi", a_t, dh))
    curvature = _integrate(solution[:, 0], solution[:, 1:], dt)
    return velocity, curvature


def _solve(normal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Regularised normal equations. Upstream multiplies by `pinv`; the matrices are symmetric
    positive definite, so an LU solve gives the same solution (to ~1e-12) at a tenth of the cost."""
    return np.linalg.solve(normal, rhs[..., None])[..., 0]


def _integrate(initial: np.ndarray, derivatives: np.ndarray, dt: float) -> np.ndarray:
    """initial + [0, cumsum(derivatives * dt)] (np.pad's padding, without its per-call overhead)."""
    out = np.zeros(derivatives.shape[:-1] + (derivatives.shape[-1] + 1,))
    np.cumsum(derivatives * dt, axis=-1, out=out[..., 1:])
    return initial[..., None] + out
