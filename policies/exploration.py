"""How RL draws plans around a diffusion planner's own, as one frozen object that travels from the RL
config to the actor that samples, the losses that take log-probs and the BC references, so the three
cannot disagree about the Gaussian they assume (`DiffusionPlanner.sample` / `chain_log_prob`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Exploration:
    eta: float = 1.0
    """1: ReCogDrive's chains from noise (DDIM eta = 1, per-step std max(sigma_k, `std`)); 0: the
    deterministic chain that is evaluated, with N(0, `std`) added per step."""
    std: float = 0.04
    """eta 1: the per-step std floor; eta 0: the std of the exploration noise (and of its log-probs)."""
    length: float = 0.0
    """eta 0: correlation length (in poses) of the noise along the plan; 0 is white noise per pose."""
    steps: int | None = None
    """eta 0: noise on the last n DDIM steps only (None: every step)."""
    speed_std: float = 0.0
    """eta 0: std of a common scaling of the plan's longitudinal positions, added to the noise."""
    noise_clip: float = 5.0
    """eta 1: the per-step noise is clipped to this many stds."""
    logprob_std_floor: float = 0.1
    """eta 1: the std floor of the chain's log-probs (eta 0 takes `std`)."""

    @property
    def log_prob_std(self) -> float:
        return self.logprob_std_floor if self.eta > 0 else self.std

    def sample_kwargs(self, explore: bool = True) -> dict:
        """`DiffusionPlanner.sample`'s keyword arguments for a chain drawn with this exploration;
        `explore=False`: the noise-free chain of the same settings."""
        return dict(
            eta=self.eta if explore else 0.0,
            std_floor=self.std,
            noise_clip=self.noise_clip,
            explore_std=self.std if self.eta == 0 and explore else 0.0,
            explore_length=self.length,
            explore_steps=self.steps,
            explore_speed_std=self.speed_std if explore else 0.0,
        )

    def log_prob_kwargs(self) -> dict:
        """`DiffusionPlanner.chain_log_prob`'s keyword arguments: the Gaussian the chain was drawn from."""
        return dict(
            eta=self.eta,
            std_floor=self.log_prob_std,
            explore_length=self.length,
            explore_steps=self.steps,
            explore_speed_std=self.speed_std,
        )
