"""Non-reactive rollout: plan -> 10 Hz reference -> LQR tracker -> kinematic bicycle (NAVSIM's PDMSimulator)."""

from navplan.scoring.simulation.rollout import simulate_plans, simulate_references

__all__ = ["simulate_plans", "simulate_references"]
