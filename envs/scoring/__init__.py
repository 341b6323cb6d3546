"""NAVSIM's PDM score, one metric per module: `score(scene, plans, version)` in `scorer`."""
