"""Trajectory selection: candidates, the learned trajectory scorer, HybridDrive, DualDrive, oracles, gates."""
