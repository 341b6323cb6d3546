"""Behavior analyses of the paper's RQ2: per-scene advantage and decisive wins between two
branches over seeds, the breakdown by tag, and driving-style statistics of plans."""

from __future__ import annotations

import numpy as np

from navplan.data.constants import PLAN_INTERVAL_S

TAUS = (0.2, 0.5, 0.9)
HARD_BRAKE = -3.0  # m/s^2: a hard-brake segment


def advantage(scores_a: np.ndarray, scores_b: np.ndarray) -> np.ndarray:
    """Per-scene advantage of branch a over b, averaged over seeds: scores [S seeds, N scenes]."""
    a, b = np.atleast_2d(scores_a), np.atleast_2d(scores_b)
    if a.shape != b.shape:
        raise ValueError(f"score tables must share [seeds, scenes], got {a.shape} and {b.shape}")
    return (a - b).mean(axis=0)


def decisive_wins(scores_a: np.ndarray, scores_b: np.ndarray, tau: float) -> dict[str, int]:
    """Scenes where one branch beats the other by more than tau in every seed (conservative counting)."""
    a, b = np.atleast_2d(scores_a), np.atleast_2d(scores_b)
    return {"a": int(np.sum(np.all(a - b > tau, axis=0))), "b": int(np.sum(np.all(b - a > tau, axis=0)))}


def win_table(
    scores_a: np.ndarray, scores_b: np.ndarray, tags: list[tuple[str, ...]], simple: set[str], taus=TAUS
) -> dict:
    """Decisive wins per tau, overall and for simple vs complex scenes (a scene is simple when all
    its tags are in `simple`)."""
    is_simple = np.array([bool(t) and set(t) <= simple for t in tags])
    a, b = np.atleast_2d(scores_a), np.atleast_2d(scores_b)
    out = {}
    for tau in taus:
        out[tau] = {
            "all": decisive_wins(a, b, tau),
            "simple": decisive_wins(a[:, is_simple], b[:, is_simple], tau),
            "complex": decisive_wins(a[:, ~is_simple], b[:, ~is_simple], tau),
        }
    return out


def behavior_statistics(plans: np.ndarray, obstacle_distance: np.ndarray | None = None) -> dict[str, float]:
    """Style of plans [N, 8, 3] (ego frame, 0.5 s): mean path speed (m/s), path length (m), minimum
    longitudinal acceleration (m/s^2), cumulative deceleration (m/s), hard-brake segments per plan,
    and the mean minimum obstacle distance (m) when given [N]."""
    xy = np.concatenate([np.zeros((len(plans), 1, 2)), np.asarray(plans)[:, :, :2]], axis=1)
    step = np.linalg.norm(np.diff(xy, axis=1), axis=2)  # [N, 8]
    speed = step / PLAN_INTERVAL_S
    accel = np.diff(speed, axis=1) / PLAN_INTERVAL_S  # [N, 7]
    out = {
        "mean_speed": float(speed.mean()),
        "path_length": float(step.sum(axis=1).mean()),
        "min_long_accel": float(accel.min(axis=1).mean()),
        "cumulative_deceleration": float((np.clip(-accel, 0, None) * PLAN_INTERVAL_S).sum(axis=1).mean()),
        "hard_brake_segments": float((accel < HARD_BRAKE).sum(axis=1).mean()),
    }
    if obstacle_distance is not None:
        out["min_obstacle_distance"] = float(np.mean(obstacle_distance))
    return out
