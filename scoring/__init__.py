"""NAVSIM's PDM score, one metric per module: `from navplan.scoring import score` scores plans on a scene
(`scorer`); the rollout is `simulation/`, PDM-Closed and its forecasts `planning/`, NAVSIM v2.2's
reactive traffic `traffic/`."""

from navplan.scoring.scorer import SCORER_VERSION, Scores, score, score_batch, score_many

__all__ = ["SCORER_VERSION", "Scores", "score", "score_batch", "score_many"]
