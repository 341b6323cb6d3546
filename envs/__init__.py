"""navplan environments: scenes, the non-reactive rollout, NAVSIM's PDM scorer, gymnasium envs."""

from envs.scene import Scene, SceneError
