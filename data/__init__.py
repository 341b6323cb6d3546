"""Scenes and where they come from: `Scene` and its validation, plain-JSON scenes, the procedural
generator and its human, and the readers of NAVSIM / OpenScene logs with nuPlan maps, NAVSIM metric
caches, Argoverse 2 logs and highway-env; the vehicle and time constants every package shares."""
