"""Batched LQR tracking on a kinematic bicycle model (NAVSIM `PDMSimulator`, `BatchLQRTracker`,
`BatchKinematicBicycleModel`), compiled with numba: the time loop is inherently sequential, so it
runs as one tight loop over (plan, step) instead of ~30 small numpy calls per step.

State layout (NAVSIM `StateIndex`): x, y, heading, vx, vy, ax, ay, steering angle, steering rate,
angular velocity, angular acceleration — rear axle, velocities and accelerations in the body frame.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from navplan.data.constants import (
    ACCEL_TIME_CONSTANT,
    LQR_HORIZON,
    LQR_Q_LATERAL,
    LQR_Q_LONGITUDINAL,
    LQR_R_LATERAL,
    LQR_R_LONGITUDINAL,
    LQR_STOPPING_GAIN,
    LQR_STOPPING_VELOCITY,
    MAX_STEERING_ANGLE,
    PLAN_INTERVAL_S,
    SIM_DT,
    STEERING_TIME_CONSTANT,
    WHEEL_BASE,
)
from navplan.scoring.simulation.profile_fit import fit_profiles
from navplan.scoring.simulation.reference import plans_to_reference
from navplan.scoring.simulation.state_index import STATE_SIZE


def simulate_references(reference: np.ndarray, ego: np.ndarray) -> np.ndarray:
    """Track reference poses [K, 41, 3] from the true ego state (or one per plan); returns states
    [K, 41, 11]. The ego is a logged state [7] (pose, velocity, acceleration: NAVSIM starts such a
    state without steering or yaw rate) or a full NAVSIM state array [11] (a metric cache's)."""
    reference = np.ascontiguousarray(reference, dtype=np.float64)
    velocity, curvature = fit_profiles(reference)
    ego = np.asarray(ego, dtype=np.float64)
    state0 = np.zeros((len(reference), STATE_SIZE))
    state0[:, : ego.shape[-1]] = ego
    return _rollout(reference, np.ascontiguousarray(velocity), np.ascontiguousarray(curvature), state0)


def simulate_plans(plans: np.ndarray, ego: np.ndarray, t0_us: int, interval_s: float = PLAN_INTERVAL_S) -> np.ndarray:
    """Ego-frame plans [K, N, 3], `interval_s` apart -> simulated states [K, 41, 11]."""
    return simulate_references(plans_to_reference(plans, ego, t0_us, interval_s), ego)


@numba.njit(cache=True)
def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


@numba.njit(cache=True)
def _rollout(reference, velocity_profile, curvature_profile, state0):
    k_plans, n_states, _ = reference.shape
    n_profile = velocity_profile.shape[1]
    dt = SIM_DT
    horizon = LQR_HORIZON
    q1, q2, q3 = LQR_Q_LATERAL
    states = np.zeros((k_plans, n_states, STATE_SIZE))
    kappa = np.zeros(horizon)
    for p in range(k_plans):
        states[p, 0] = state0[p]
        for k in range(1, n_states):
            s = states[p, k - 1]
            it = k - 1
            # --- tracker: initial errors against reference pose `it`
            xr, yr, hr = reference[p, it, 0], reference[p, it, 1], reference[p, it, 2]
            ex, ey = s[0] - xr, s[1] - yr
            e_lat = -ex * math.sin(hr) + ey * math.cos(hr)
            e_head = _wrap(s[2] - hr)
            steer = s[7]
            v0 = s[3]
            ref_idx = min(it + horizon, n_profile - 1)
            v_ref = velocity_profile[p, ref_idx]
            length = ref_idx - it
            for i in range(horizon):
                kappa[i] = curvature_profile[p, it + i] if i < length else curvature_profile[p, ref_idx]
            if v_ref <= LQR_STOPPING_VELOCITY and v0 <= LQR_STOPPING_VELOCITY:
                accel_cmd = -LQR_STOPPING_GAIN * (v0 - v_ref)
                steer_rate_cmd = 0.0
            else:
                b_lon = horizon * dt
                accel_cmd = (
                    -1.0
                    / (b_lon * LQR_Q_LONGITUDINAL * b_lon + LQR_R_LONGITUDINAL)
                    * b_lon
                    * LQR_Q_LONGITUDINAL
                    * (v0 - v_ref)
                )
                # compose the 10-step lateral affine dynamics x_N = A x_0 + B u + g
                a00, a01, a02 = 1.0, 0.0, 0.0
                a10, a11, a12 = 0.0, 1.0, 0.0
                a20, a21, a22 = 0.0, 0.0, 1.0
                b0, b1, b2 = 0.0, 0.0, 0.0
                g0, g1, g2 = 0.0, 0.0, 0.0
                for i in range(horizon):
                    vi = v0 + i * dt * accel_cmd
                    m01 = vi * dt
                    m12 = vi * dt / WHEEL_BASE
                    aff1 = -vi * kappa[i] * dt
                    # A <- M A (M = I + m01 e01 + m12 e12)
                    n00, n01, n02 = a00 + m01 * a10, a01 + m01 * a11, a02 + m01 * a12
                    n10, n11, n12 = a10 + m12 * a20, a11 + m12 * a21, a12 + m12 * a22
                    a00, a01, a02, a10, a11, a12 = n00, n01, n02, n10, n11, n12
                    # B <- M B + [0, 0, dt]
                    nb0, nb1 = b0 + m01 * b1, b1 + m12 * b2
                    b0, b1, b2 = nb0, nb1, b2 + dt
                    # g <- M g + [0, aff1, 0]
                    ng0, ng1 = g0 + m01 * g1, g1 + m12 * g2 + aff1
                    g0, g1 = ng0, ng1
                f0 = a00 * e_lat + a01 * e_head + a02 * steer + g0
                f1 = a10 * e_lat + a11 * e_head + a12 * steer + g1
                f2 = a20 * e_lat + a21 * e_head + a22 * steer + g2
                f1 = math.atan2(math.sin(f1), math.cos(f1))
                f2 = math.atan2(math.sin(f2), math.cos(f2))
                btq0, btq1, btq2 = b0 * q1, b1 * q2, b2 * q3
                inv = -1.0 / (btq0 * b0 + btq1 * b1 + btq2 * b2 + LQR_R_LATERAL)
                steer_rate_cmd = inv * (btq0 * f0 + btq1 * f1 + btq2 * f2)
            # --- kinematic bicycle: first-order command lags, then explicit Euler
            accel = s[5] + dt / (dt + ACCEL_TIME_CONSTANT) * (accel_cmd - s[5])
            ideal_steer = dt * steer_rate_cmd + steer
            filtered_steer = steer + dt / (dt + STEERING_TIME_CONSTANT) * (ideal_steer - steer)
            steer_rate = (filtered_steer - steer) / dt
            out = states[p, k]
            out[0] = s[0] + dt * (s[3] * math.cos(s[2]))
            out[1] = s[1] + dt * (s[3] * math.sin(s[2]))
            out[2] = _wrap(s[2] + dt * (s[3] * math.tan(steer) / WHEEL_BASE))
            out[3] = s[3] + dt * accel
            out[4] = 0.0
            out[5] = accel
            out[6] = 0.0
            new_steer = steer + dt * steer_rate
            out[7] = min(max(new_steer, -MAX_STEERING_ANGLE), MAX_STEERING_ANGLE)
            out[8] = steer_rate
            out[9] = out[3] * math.tan(out[7]) / WHEEL_BASE
            out[10] = (out[9] - s[9]) / dt
    return states
