"""The losses as TorchRL `LossModule`s with named outputs.

- `DiffusionILLoss`: epsilon-MSE of the DDPM forward process on the human plan (`loss_diffusion`).
- `DiffGRPOLoss`: ReCogDrive's DiffGRPO (ReCogDrive, arXiv:2506.08052): the chain's per-step log-probs
  under the current network, weighted by the group-normalised advantage and the denoising discount
  gamma^(K-1-k), averaged (`loss_policy`; REINFORCE, or PPO-style ratio clipping against the
  sampling log-probs with `clip_epsilon`), plus `bc_coeff` x the negative log-prob of chains the
  frozen IL policy sampled (`loss_bc`).
- `EvaluatedPlanGRPOLoss`: DiffGRPO's group advantages on the plan that is evaluated: each sampled
  plan's log-prob under N(plan_theta, std^2 L L^T), plan_theta the deterministic chain's output
  differentiated through all its steps (`loss_policy`), plus `bc_coeff` x the same log-prob of the
  frozen IL policy's deterministic plan (`loss_bc`, a pull back toward it).
- `DiffusionAWRLoss`: diffusion advantage-weighted regression (DAWR, a baseline of DPPO, Ren et
  al. 2024): the epsilon-MSE on the policy's own sampled plans, each weighted by
  exp(advantage / temperature) (clipped; groups whose plans all scored the same carry no signal
  and weigh 0), plus `bc_coeff` x the epsilon-MSE on plans the frozen IL policy sampled.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from navplan.policies.diffusion import (
    exploration_log_prob,
    smooth_noise_factor,
    speed_scaled_factor,
)
from navplan.policies.dit import drive_at
from navplan.policies.exploration import Exploration
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.data import observation_of


class DiffusionILLoss(LossModule):
    """Epsilon-MSE of the DDPM forward process on the demonstrated plan.

    Example:
        >>> loss = DiffusionILLoss(planner)
        >>> loss(demonstrations(cache)[:64], generator)["loss_diffusion"].backward()
    """

    @dataclass
    class _AcceptedKeys:
        target: NestedKey = "target"
        """The demonstrated plan [N, 8, 3] (metres, ego frame)."""

    default_keys = _AcceptedKeys

    def __init__(self, planner: DiffusionPlanner):
        super().__init__()
        self.planner = planner

    def forward(self, tensordict: TensorDictBase, generator: torch.Generator | None = None) -> TensorDict:
        loss = self.planner.il_loss(observation_of(tensordict), tensordict[self.tensor_keys.target], generator)
        return TensorDict({"loss_diffusion": loss}, batch_size=[])


class DiffGRPOLoss(LossModule):
    """ReCogDrive's DiffGRPO: the chain's per-step log-probs under the current network (the Gaussian
    of `exploration`), weighted by the group advantage and the denoising discount; plus BC.

    Example:
        >>> loss = DiffGRPOLoss(planner, Exploration(), gamma_denoising=0.6, bc_coeff=0.1)
        >>> losses = loss(data)  # data: the actor's chains with `advantage`
        >>> (losses["loss_policy"] + losses["loss_bc"]).backward()
    """

    @dataclass
    class _AcceptedKeys:
        chain: NestedKey = "chain"
        advantage: NestedKey = "advantage"
        sample_log_prob: NestedKey = "chain_log_prob"
        """The sampling log-probs (ratio clipping only)."""
        reference_chain: NestedKey = "ref_chain"
        bc_mask: NestedKey = "bc_mask"
        groups: NestedKey = "scene_index"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        planner: DiffusionPlanner,
        exploration: Exploration = Exploration(),
        *,
        gamma_denoising: float = 0.6,
        bc_coeff: float = 0.1,
        clip_epsilon: float | None = None,
    ):
        super().__init__()
        self.planner, self.exploration = planner, exploration
        self.gamma_denoising, self.bc_coeff, self.clip_epsilon = gamma_denoising, bc_coeff, clip_epsilon

    def discount(self, steps: int, device=None) -> torch.Tensor:
        """[K] weights gamma^(K-1-k): the step that lands on x0 counts most."""
        return self.gamma_denoising ** torch.arange(steps - 1, -1, -1, dtype=torch.float32, device=device)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Needs the observation keys, `chain` [N, K+1, 8, 3], `advantage` [N] (or [N, 1]); with clipping
        `chain_log_prob` [N, K]; with BC `ref_chain` [N, K+1, 8, 3] and `bc_mask` [N]."""
        keys = self.tensor_keys
        groups = tensordict[keys.groups] if keys.groups in tensordict.keys() else None
        cond = self.planner.encode(observation_of(tensordict), groups)
        # [N, K]
        log_prob = self.planner.chain_log_prob(cond, tensordict[keys.chain], **self.exploration.log_prob_kwargs())
        advantage = tensordict[keys.advantage].reshape(-1, 1).to(log_prob)
        weight = self.discount(log_prob.shape[1], log_prob.device)[None]
        out = {}
        if self.clip_epsilon is None:
            out["loss_policy"] = -(log_prob * advantage * weight).mean()
        else:
            ratio = torch.exp(log_prob - tensordict[keys.sample_log_prob].to(log_prob))
            clipped = ratio.clamp(1 - self.clip_epsilon, 1 + self.clip_epsilon)
            out["loss_policy"] = -(torch.minimum(ratio * advantage, clipped * advantage) * weight).mean()
            out["clip_fraction"] = ((ratio - 1).abs() > self.clip_epsilon).float().mean().detach()
            out["mean_ratio"] = ratio.mean().detach()
        if self.bc_coeff > 0 and keys.reference_chain in tensordict.keys():
            mask = tensordict[keys.bc_mask].reshape(-1) > 0
            ref_cond = {k: v[mask] for k, v in cond.items()}
            ref_log_prob = self.planner.chain_log_prob(
                ref_cond, tensordict[keys.reference_chain][mask], **self.exploration.log_prob_kwargs()
            )
            out["loss_bc"] = -self.bc_coeff * ref_log_prob.mean()
        return TensorDict(out, batch_size=[])


class EvaluatedPlanGRPOLoss(LossModule):
    """The policy gradient of the Gaussian-perturbed deterministic planner (`exploration` with eta 0:
    its std, correlation length and speed std are the Gaussian's). The chain log-prob
    (`DiffGRPOLoss`) credits each step's mean at the stored noisy states; here the sampled plans
    (noise on the last step only, around the noise-free chain) pull the noise-free output itself,
    through every denoising step, toward the plans that scored better.

    Example:
        >>> loss = EvaluatedPlanGRPOLoss(planner, Exploration(eta=0.0, std=0.03, length=2.5), group_size=16)
        >>> loss(data)["loss_policy"].backward()  # data: groups of 16 rows per scene with `advantage`
    """

    @dataclass
    class _AcceptedKeys:
        chain: NestedKey = "chain"
        """[N, K+1, 8, 3], its last entry the sampled plan (normalised, before the clamp)."""
        advantage: NestedKey = "advantage"
        reference_chain: NestedKey = "ref_chain"
        speed_log_noise: NestedKey = "speed_log_noise"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        planner: DiffusionPlanner,
        exploration: Exploration,
        group_size: int,
        *,
        bc_coeff: float = 0.1,
        speed_scale_std: float = 0.0,
    ):
        super().__init__()
        self.planner, self.exploration, self.group_size, self.bc_coeff = planner, exploration, group_size, bc_coeff
        self.std, self.speed_std = exploration.std, exploration.speed_std
        self.speed_scale_std = speed_scale_std
        self.factor = smooth_noise_factor(exploration.length) if exploration.length > 0 else None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Needs the observation keys, `chain` [N, K+1, 8, 3] (its last entry the sampled plan,
        normalised, before the clamp), `advantage` [N], groups of `group_size` consecutive rows of one
        scene; with BC `ref_chain` on each group's first row; with `speed_scale_std` each row's
        `speed_log_noise` [N] (the offset of its learnt log speed scale)."""
        leaders = torch.arange(tensordict.shape[0]) % self.group_size == 0
        cond = self.planner.encode({k: v[leaders] for k, v in observation_of(tensordict).items()})
        out = self.planner.sample(cond, eta=0.0)
        evaluated = out["chain"][:, -1]  # [B, 8, 3], with gradients through the chain
        keys = self.tensor_keys
        advantage = tensordict[keys.advantage].reshape(-1).to(evaluated)
        losses = {}
        # the covariance the actor sampled with: its speed direction from the plan itself (detached)
        factor = speed_scaled_factor(self.factor, evaluated, self.speed_std / self.std)
        if self.speed_scale_std > 0:
            # each row was drawn around the plan at its own scale s_i = s exp(noise_i): the plan term sees s_i
            # as drawn (no gradient to s), the scale gets the score of its Gaussian in log s (REINFORCE), only that;
            # BC keeps the plans near IL's at the scale the reward sets: it does not move s either
            log_scale = self.planner.head.speed_log_scale
            drawn = log_scale.detach() + tensordict[keys.speed_log_noise].reshape(-1).to(evaluated)
            limit = self.planner.head.config.speed_decel_limit
            mean = drive_at(
                out["unscaled"].repeat_interleave(self.group_size, dim=0),
                drawn.exp(),
                cond["ego_speed"].repeat_interleave(self.group_size, dim=0),
                limit,
            )
            row_factor = speed_scaled_factor(self.factor, mean, self.speed_std / self.std)
            bc_plan = drive_at(out["unscaled"], log_scale.detach().exp(), cond["ego_speed"], limit)
            scale_log_prob = -0.5 * ((drawn - log_scale) / self.speed_scale_std) ** 2  # up to a constant, per row
            # one element of 8 x 3 + 1
            losses["loss_speed_scale"] = -(scale_log_prob * advantage).mean() / evaluated[0].numel()
        else:
            mean, bc_plan = evaluated.repeat_interleave(self.group_size, dim=0), evaluated
            row_factor = (
                factor.repeat_interleave(self.group_size, dim=0) if factor is not None and factor.dim() == 4 else factor
            )
        log_prob = exploration_log_prob(tensordict[keys.chain][:, -1], mean, self.std, row_factor)
        losses["loss_policy"] = -(log_prob * advantage).mean()
        if self.bc_coeff > 0 and keys.reference_chain in tensordict.keys():
            reference = tensordict[keys.reference_chain][leaders][:, -1]
            losses["loss_bc"] = -self.bc_coeff * exploration_log_prob(reference, bc_plan, self.std, factor).mean()
        return TensorDict(losses, batch_size=[])


class DiffusionAWRLoss(LossModule):
    """Diffusion advantage-weighted regression: the epsilon-MSE on the policy's own sampled plans,
    each weighted by exp(advantage / temperature), plus BC on the frozen IL policy's plans.

    Example:
        >>> loss = DiffusionAWRLoss(planner, temperature=1.0, bc_coeff=0.1)
        >>> loss(data, generator)["loss_policy"].backward()
    """

    @dataclass
    class _AcceptedKeys:
        action: NestedKey = "action"
        advantage: NestedKey = "advantage"
        reference_action: NestedKey = "ref_action"
        bc_mask: NestedKey = "bc_mask"

    default_keys = _AcceptedKeys

    def __init__(
        self, planner: DiffusionPlanner, *, temperature: float = 1.0, max_weight: float = 20.0, bc_coeff: float = 0.1
    ):
        super().__init__()
        self.planner = planner
        self.temperature, self.max_weight, self.bc_coeff = temperature, max_weight, bc_coeff

    def weights(self, advantage: torch.Tensor) -> torch.Tensor:
        """exp(A / temperature) clipped to max_weight; 0 where A is exactly 0 (a group without spread)."""
        advantage = advantage.reshape(-1).float()
        weight = torch.exp(advantage / self.temperature).clamp(max=self.max_weight)
        return torch.where(advantage == 0, torch.zeros_like(weight), weight)

    def forward(self, tensordict: TensorDictBase, generator: torch.Generator | None = None) -> TensorDict:
        """Needs the observation keys, `action` [N, 8, 3] (sampled plans, metres), `advantage` [N];
        with BC `ref_action` [N, 8, 3] and `bc_mask` [N]."""
        keys = self.tensor_keys
        groups = tensordict["scene_index"] if "scene_index" in tensordict.keys() else None
        cond = self.planner.encode(observation_of(tensordict), groups)
        weight = self.weights(tensordict[keys.advantage])
        out = {
            "loss_policy": self.planner.denoising_loss(cond, tensordict[keys.action].float(), generator, weight)
            if weight.sum() > 0
            else torch.zeros((), requires_grad=True),
            "mean_weight": weight.mean().detach(),
        }
        if self.bc_coeff > 0 and keys.reference_action in tensordict.keys():
            mask = tensordict[keys.bc_mask].reshape(-1) > 0
            ref_cond = {k: v[mask] for k, v in cond.items()}
            out["loss_bc"] = self.bc_coeff * self.planner.denoising_loss(
                ref_cond, tensordict[keys.reference_action][mask].float(), generator
            )
        return TensorDict(out, batch_size=[])
