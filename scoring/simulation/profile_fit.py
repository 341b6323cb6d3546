"""Velocity and curvature profiles fitted to reference poses (NAVSIM `batch_lqr_utils`).

Two regularised least-squares problems per plan, compiled and solved plan by plan (so a plan's
profiles never depend on the plans batched with it):
- velocity: one constant solver matrix (the design matrix's Gram matrix is heading-free);
- curvature: upstream solves the dense normal equations in (initial curvature, curvature rates).
  Written in the curvatures z_i themselves (z_0 = x_0, x_j = (z_j - z_{j-1}) / dt) the same problem
  is min sum (v_i dt z_i - dh_i)^2 + q0 z_0^2 + (lambda / dt^2) sum (z_j - z_{j-1})^2, whose normal
  matrix is tridiagonal: O(M) instead of O(M^3), the same minimiser to rounding.
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np

from navplan.data.constants import (
    LQR_CURVATURE_RATE_PENALTY,
    LQR_INITIAL_CURVATURE_PENALTY,
    LQR_JERK_PENALTY,
    SIM_DT,
)
from navplan.data.geometry import wrap_angle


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
def velocity_solver(m: int, dt: float) -> np.ndarray:
    """(C^T C + lambda R^T R)^-1 C^T for the velocity fit: C[i, 0] = dt, C[i, j] = dt^2 for 1 <= j <= i."""
    c = np.tril(np.full((m, m), dt**2))
    c[:, 0] = dt
    normal = c.T @ c + LQR_JERK_PENALTY * _jerk_regulariser(m)
    solver = np.linalg.solve(normal, c.T)
    solver.flags.writeable = False
    return solver


def fit_profiles(poses: np.ndarray, dt: float = SIM_DT) -> tuple[np.ndarray, np.ndarray]:
    """Reference poses [K, M+1, 3] -> (velocity [K, M], curvature [K, M])."""
    poses = np.ascontiguousarray(poses, dtype=np.float64)
    heading_steps = np.ascontiguousarray(wrap_angle(np.diff(poses[..., 2], axis=1)))
    m = poses.shape[1] - 1
    return _fit(
        poses,
        heading_steps,
        velocity_solver(m, dt),
        dt,
        LQR_INITIAL_CURVATURE_PENALTY,
        LQR_CURVATURE_RATE_PENALTY / dt**2,
    )


@numba.njit(cache=True)
def _fit(poses, heading_steps, solver, dt, initial_penalty, rate_penalty):
    k, m = heading_steps.shape
    velocity = np.empty((k, m))
    curvature = np.empty((k, m))
    along = np.empty(m)
    diagonal = np.empty(m)
    rhs = np.empty(m)
    for p in range(k):
        # velocity: solution = solver @ along, then v = v0 + cumsum(accelerations * dt)
        for i in range(m):
            h = poses[p, i, 2]
            along[i] = np.cos(h) * (poses[p, i + 1, 0] - poses[p, i, 0]) + np.sin(h) * (
                poses[p, i + 1, 1] - poses[p, i, 1]
            )
        v0 = 0.0
        for j in range(m):
            v0 += solver[0, j] * along[j]
        velocity[p, 0] = v0
        total = 0.0
        for r in range(1, m):
            acceleration = 0.0
            for j in range(m):
                acceleration += solver[r, j] * along[j]
            total += acceleration * dt
            velocity[p, r] = v0 + total
        # curvature: the tridiagonal normal equations in z (see the module docstring), Thomas' algorithm
        for i in range(m):
            w = velocity[p, i] * dt
            diagonal[i] = w * w + rate_penalty * ((i > 0) + (i < m - 1))
            rhs[i] = w * heading_steps[p, i]
        diagonal[0] += initial_penalty
        for i in range(1, m):
            factor = -rate_penalty / diagonal[i - 1]
            diagonal[i] += factor * rate_penalty
            rhs[i] -= factor * rhs[i - 1]
        curvature[p, m - 1] = rhs[m - 1] / diagonal[m - 1]
        for i in range(m - 2, -1, -1):
            curvature[p, i] = (rhs[i] + rate_penalty * curvature[p, i + 1]) / diagonal[i]
    return velocity, curvature
