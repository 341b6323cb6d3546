"""The diffusion planner as a TorchRL policy: a `TensorDictModuleBase` that samples a stochastic
DDIM chain (eta = 1, ReCogDrive's exploration floors) and writes `action` (plans in metres),
`chain` and the detached `chain_log_prob` under the sampling Gaussians. Its noise comes from its
own generator, reseeded per call from (seed, call count), so a resumed run draws the same noise.
With eta = 0 it explores around the deterministic chain instead: N(0, std_floor) per step from the
prior mean (`DiffusionPlanner.sample(explore_std=...)`), optionally correlated along the poses
(`explore_length`) and with a common speed scaling (`explore_speed_std`); with `speed_scale_std`
each chain also drives at its own learnt speed scale s exp(N(0, std^2)), the offset written as
`speed_log_noise` (RL's exploration of the head's scale, which the loss credits by its score)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from navplan.policies.planner import DiffusionPlanner
from navplan.rl.data import MODEL_INPUTS


class DiffusionActor(TensorDictModuleBase):
    out_keys = ["action", "chain", "chain_log_prob"]

    def __init__(self, planner: DiffusionPlanner, observation_keys: list[str], seed: int = 0, eta: float = 1.0,
                 std_floor: float = 0.04, noise_clip: float = 5.0, logprob_std_floor: float = 0.1,
                 explore_length: float = 0.0, leader_every: int = 0,
                 explore_steps=None, explore_speed_std: float = 0.0, speed_scale_std: float = 0.0):
        super().__init__()
        self.planner = planner
        self.in_keys = [k for k in observation_keys if k in MODEL_INPUTS]
        self.seed, self.calls = seed, 0
        self.eta, self.std_floor, self.noise_clip, self.logprob_std_floor = eta, std_floor, noise_clip, logprob_std_floor
        self.explore_length, self.explore_steps, self.explore_speed_std = explore_length, explore_steps, explore_speed_std
        self.speed_scale_std = speed_scale_std
        if speed_scale_std > 0:
            self.out_keys = [*self.out_keys, "speed_log_noise"]
        if planner.backbone.frozen:  # RL's: the loss and BC reuse the tokens instead of running the backbone twice more
            self.out_keys = [*self.out_keys, "backbone_tokens"]
        self.leader_every = leader_every  # > 0: every leader_every-th row plays the noise-free chain (a baseline)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.calls)
        self.calls += 1
        obs = {k: tensordict[k] for k in self.in_keys}
        groups = tensordict["scene_index"] if "scene_index" in tensordict.keys() else None
        cond = self.planner.encode(obs, groups)
        rows = len(tensordict)
        leaders = torch.arange(rows) % self.leader_every == 0 if self.leader_every > 0 else torch.zeros(rows, dtype=torch.bool)
        speed_log_noise = None
        if self.speed_scale_std > 0:  # the leaders play the noise-free plan at the scale itself
            speed_log_noise = torch.where(leaders, 0.0, self.speed_scale_std * torch.randn(rows, generator=generator))
            tensordict.set("speed_log_noise", speed_log_noise)
        out = self.planner.sample(cond, eta=self.eta, generator=generator, std_floor=self.std_floor, noise_clip=self.noise_clip,
                                  explore_std=self.std_floor if self.eta == 0 else 0.0, explore_length=self.explore_length,
                                  explore_steps=self.explore_steps, explore_speed_std=self.explore_speed_std, speed_log_noise=speed_log_noise)
        if self.leader_every > 0:
            clean = self.planner.sample({k: v[leaders] for k, v in cond.items()}, eta=0.0)
            out["plans"][leaders] = clean["plans"]
            out["chain"][leaders] = clean["chain"]
        if self.planner.backbone.frozen:
            tensordict.set("backbone_tokens", cond["backbone_tokens"])
        tensordict.set("action", out["plans"].float())
        tensordict.set("chain", out["chain"])
        tensordict.set("chain_log_prob", self.planner.chain_log_prob(cond, out["chain"], self.eta, self.logprob_std_floor,
                                                                            self.explore_length, self.explore_steps, self.explore_speed_std))
        return tensordict
