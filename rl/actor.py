"""The diffusion planner as a TorchRL policy: a `TensorDictModuleBase` that samples a stochastic
DDIM chain (eta = 1, ReCogDrive's exploration floors) and writes `action` (plans in metres),
`chain` and the detached `chain_log_prob` under the sampling Gaussians. Its noise comes from its
own generator, reseeded per call from (seed, call count), so a resumed run draws the same noise.
With eta = 0 it explores around the deterministic chain instead: N(0, std) per step from the prior
mean, optionally correlated along the poses and with a common speed scaling (one `Exploration`
holds these settings, shared with the losses); with `speed_scale_std`
each chain also drives at its own learnt speed scale s exp(N(0, std^2)), the offset written as
`speed_log_noise` (RL's exploration of the head's scale, which the loss credits by its score)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from navplan.policies.exploration import Exploration
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.data import MODEL_INPUTS
from navplan.rl.training import stream_generator


class DiffusionActor(TensorDictModuleBase):
    """`actor(tensordict)` writes `action` [N, 8, 3], `chain` [N, K+1, 8, 3], `chain_log_prob` [N, K]
    (and `speed_log_noise`, `backbone_tokens` where used) for the observation keys it reads.

    Example:
        >>> keys = list(PlanningEnv.observation_keys(OBSERVATION))
        >>> actor = DiffusionActor(planner, keys, Exploration(eta=0.0, std=0.03))
        >>> data = actor(env.reset())  # a TorchRL collector calls it the same way
    """

    out_keys = ["action", "chain", "chain_log_prob"]

    def __init__(
        self,
        planner: DiffusionPlanner,
        observation_keys: list[str],
        exploration: Exploration = Exploration(),
        *,
        seed: int = 0,
        leader_every: int = 0,
        speed_scale_std: float = 0.0,
    ):
        super().__init__()
        self.planner, self.exploration = planner, exploration
        self.in_keys = [k for k in observation_keys if k in MODEL_INPUTS]
        self.seed, self.calls = seed, 0
        self.speed_scale_std = speed_scale_std
        if speed_scale_std > 0:
            self.out_keys = [*self.out_keys, "speed_log_noise"]
        if planner.backbone.frozen:  # RL's: the loss and BC reuse the tokens instead of running the backbone twice more
            self.out_keys = [*self.out_keys, "backbone_tokens"]
        self.leader_every = leader_every  # > 0: every leader_every-th row plays the noise-free chain (a baseline)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        generator = stream_generator(self.seed, "train_noise", self.calls)
        self.calls += 1
        obs = {k: tensordict[k] for k in self.in_keys}
        groups = tensordict["scene_index"] if "scene_index" in tensordict.keys() else None
        cond = self.planner.encode(obs, groups)
        rows = len(tensordict)
        leaders = (
            torch.arange(rows) % self.leader_every == 0
            if self.leader_every > 0
            else torch.zeros(rows, dtype=torch.bool)
        )
        speed_log_noise = None
        if self.speed_scale_std > 0:  # the leaders play the noise-free plan at the scale itself
            speed_log_noise = torch.where(leaders, 0.0, self.speed_scale_std * torch.randn(rows, generator=generator))
            tensordict.set("speed_log_noise", speed_log_noise)
        out = self.planner.sample(
            cond, generator=generator, speed_log_noise=speed_log_noise, **self.exploration.sample_kwargs()
        )
        if self.leader_every > 0:
            clean = self.planner.sample({k: v[leaders] for k, v in cond.items()}, eta=0.0)
            out["plans"][leaders] = clean["plans"]
            out["chain"][leaders] = clean["chain"]
        if self.planner.backbone.frozen:
            tensordict.set("backbone_tokens", cond["backbone_tokens"])
        tensordict.set("action", out["plans"].float())
        tensordict.set("chain", out["chain"])
        tensordict.set(
            "chain_log_prob", self.planner.chain_log_prob(cond, out["chain"], **self.exploration.log_prob_kwargs())
        )
        return tensordict
