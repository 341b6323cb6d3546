"""`DiffusionPlanner` = a backbone + the DiT head: a torch module and a `Policy`.

Sampling is DDIM over the cosine schedule. `eta = 0` is deterministic: the chain starts at the
prior's mean (zeros) and adds no noise, so a plan is a pure function of the observation.
`eta > 0` starts from Gaussian noise and adds per-step noise with std max(sigma_t, floor), the
noise clipped (ReCogDrive: floor 1e-4 and clip 1 at evaluation; 0.04 and 5 when RL explores).
Saved as `model.safetensors` + `config.json` in one folder.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from navplan.core.atomic import atomic_path, write_json
from navplan.core.fingerprint import qualified_name, weights_digest
from navplan.data.scene import Scene
from navplan.envs.observation import OBSERVATION_VERSION, ObservationConfig
from navplan.policies.backbones import make_backbone
from navplan.policies.base import ObsBatch, Policy, batch_size
from navplan.policies.diffusion import (
    DDIMSchedule,
    correlated,
    cosine_alphas_cumprod,
    ddim_mean,
    denormalize_trajectory,
    exploration_log_prob,
    first_exploring_step,
    gaussian_log_prob,
    normalize_trajectory,
    smooth_noise_factor,
    speed_scaled_factor,
)
from navplan.policies.dit import PRESETS, DiTConfig, DiTHead


@dataclass(frozen=True)
class PlannerConfig:
    """A planner: which backbone, which head, frozen or not."""

    backbone: str = "resnet"
    """A name of `policies.backbones.BACKBONES` (or "timm")."""
    backbone_kwargs: dict = field(default_factory=dict)
    head: str = "cpu"
    """A preset of `policies.dit.PRESETS`: "paper" (ReCogDrive small) or "cpu"."""
    head_overrides: dict = field(default_factory=dict)
    """Fields of DiTConfig to change (width, depth, heads, inference_steps, ...)."""
    freeze_backbone: bool = False
    name: str = "diffusion"
    observation: dict = field(default_factory=lambda: {"bev": True})
    """The env's observation config it was trained on (`ObservationConfig` fields): what it must be given."""
    observation_version: int = OBSERVATION_VERSION
    """The observation layout it was trained on; a planner of another layout refuses to load."""

    def dit_config(self) -> DiTConfig:
        if self.head not in PRESETS:
            raise ValueError(f"unknown head preset {self.head!r}; known: {sorted(PRESETS)}")
        return dataclasses.replace(PRESETS[self.head], **self.head_overrides)


class PlannerLoadError(ValueError):
    """A saved planner folder whose config or weights cannot be read; the message names the file."""


class DiffusionPlanner(nn.Module, Policy):
    """A `Policy` made of a scene backbone (`policies.backbones`) and the ReCogDrive DiT head: DDIM
    over normalised 8 x 3 plans, conditioned on the backbone's tokens and the ego status.

    `plan(obs_batch)` is the deterministic chain (eta 0, from the prior mean); `sample(cond, ...)` the
    stochastic one RL explores with; `il_loss` the imitation objective; `chain_log_prob` the per-step
    log-probs RL's losses take. `save(folder)` / `load(folder)` write and read `model.safetensors` +
    `config.json` (nothing is downloaded). Example:

        >>> planner = DiffusionPlanner.load("results/il/fast/best")
        >>> plans = planner.plan(obs_batch)  # [B, 8, 3] metres, ego frame
    """

    def __init__(self, config: PlannerConfig = PlannerConfig()):
        nn.Module.__init__(self)
        self.config = config
        self.name = config.name
        self.backbone = make_backbone(config.backbone, **config.backbone_kwargs)
        if config.freeze_backbone:
            self.backbone.freeze()
        self.head = DiTHead(config.dit_config(), self.backbone.dim)
        dit = config.dit_config()
        self.schedule = DDIMSchedule(dit.train_steps, dit.inference_steps)
        self.register_buffer("alphas_cumprod", cosine_alphas_cumprod(dit.train_steps).float(), persistent=False)

    # --- inputs ---------------------------------------------------------------------------------
    @torch.no_grad()
    def backbone_tokens(self, obs: dict[str, torch.Tensor], batch_size: int = 64) -> torch.Tensor:
        """Tokens [N, L, d] of a frozen backbone, in batches (to cache them for training)."""
        self.backbone.eval()
        n = len(next(iter(obs.values())))
        return torch.cat(
            [self.backbone({k: v[i : i + batch_size] for k, v in obs.items()}) for i in range(0, n, batch_size)]
        )

    def tensors(self, obs_batch: ObsBatch) -> dict[str, torch.Tensor]:
        device = self.alphas_cumprod.device
        return {k: torch.as_tensor(np.asarray(v), dtype=torch.float32, device=device) for k, v in obs_batch.items()}

    def encode(self, obs: dict[str, torch.Tensor], groups: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The conditioning of a chain: backbone tokens projected, pooled; status; history.

        `obs["backbone_tokens"]`, when present, replaces the backbone forward (a frozen backbone's
        tokens computed once per scene); `groups` [B] (e.g. scene indices) encodes each distinct
        observation once and shares it, as G samples of one scene need."""
        if groups is not None:
            _, inverse = torch.unique(groups, return_inverse=True)
            first = torch.full((int(inverse.max()) + 1,), len(groups), dtype=torch.long)
            first = first.scatter_reduce(0, inverse, torch.arange(len(groups)), reduce="amin")
            cond = self.encode({k: v[first] for k, v in obs.items()})
            return {k: v[inverse] for k, v in cond.items()}
        tokens = obs["backbone_tokens"] if "backbone_tokens" in obs else self.backbone(obs)
        history = obs["ego_history"][:, :, :3].flatten(1)  # 4 poses (x, y, heading) in the current frame
        cond = self.head.condition(tokens, obs["ego_status"], history)
        cond["backbone_tokens"] = tokens  # a frozen backbone's: reused by whoever conditions on the same scenes again
        cond["backbone_pooled"] = tokens.mean(dim=1)
        # vx, vy: what an eased speed scale starts from
        cond["ego_speed"] = torch.linalg.vector_norm(obs["ego_status"][:, 4:6], dim=-1)
        return cond

    # --- diffusion --------------------------------------------------------------------------------
    def il_loss(
        self, obs: dict[str, torch.Tensor], target: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """epsilon-MSE of the DDPM forward process on the normalised target plans [B, 8, 3]."""
        return self.denoising_loss(self.encode(obs), target, generator)

    def denoising_loss(
        self,
        cond: dict[str, torch.Tensor],
        target: torch.Tensor,
        generator: torch.Generator | None = None,
        weights: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """epsilon-MSE on target plans [B, 8, 3] (metres) under an encoded conditioning, optionally
        weighted per plan (weights [B], e.g. advantage weights of RL samples)."""
        x0 = normalize_trajectory(target)
        b = x0.shape[0]
        t = torch.randint(0, self.schedule.train_steps, (b,), generator=generator, device=x0.device)
        noise = torch.randn(x0.shape, generator=generator, device=x0.device)
        a = self.alphas_cumprod[t][:, None, None]
        x_t = a.sqrt() * x0 + (1 - a).sqrt() * noise
        eps, _ = self.head(x_t, t.float(), cond)
        per_plan = ((eps - noise) ** 2).mean(dim=(1, 2))
        return per_plan.mean() if weights is None else (per_plan * weights).sum() / weights.sum().clamp(min=1e-8)

    def sample(
        self,
        cond: dict[str, torch.Tensor],
        eta: float = 0.0,
        generator: torch.Generator | None = None,
        std_floor: float = 1e-4,
        noise_clip: float = 1.0,
        explore_std: float = 0.0,
        explore_length: float = 0.0,
        explore_steps: int | None = None,
        explore_speed_std: float = 0.0,
        speed_log_noise: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """A DDIM chain. Returns `chain` [B, K + 1, 8, 3] (normalised x_T ... x_0), `plans` [B, 8, 3]
        (metres), `decision` [B, 8, 512] at the last step, `std` [K] used per step and `unscaled`
        [B, 8, 3], the last step's mean before the head's speed scale.

        eta > 0 starts from noise and adds max(sigma_k, std_floor) per step (ReCogDrive). eta = 0 is
        the deterministic chain from the prior mean; with `explore_std` > 0 each of its steps gets
        N(0, explore_std) noise: exploration centred on the plan that is evaluated; `explore_length` > 0
        correlates that noise along the 8 poses (`smooth_noise_factor`); `explore_steps` = n puts it on
        the last n steps only (noise on early steps is amplified by the x0 rebuild at low alpha);
        `explore_speed_std` > 0 adds a common scaling of the step mean's longitudinal positions by
        1 + N(0, explore_speed_std^2) (`speed_scaled_factor`: braking and faster plans);
        `speed_log_noise` [B] offsets each chain's learnt log speed scale (RL exploring the scale)."""
        b = cond["status"].shape[0]
        # float32 as trained; float64 where a test needs the exact density
        device, dtype = cond["status"].device, cond["status"].dtype
        shape = (b, 8, 3)
        x = (
            torch.zeros(shape, device=device, dtype=dtype)
            if eta == 0
            else torch.randn(shape, generator=generator, device=device, dtype=dtype)
        )
        chain, stds = [x], []
        decision = None
        factor = smooth_noise_factor(explore_length).to(device=device, dtype=dtype) if explore_length > 0 else None
        parameters = self.schedule.step_parameters(eta)
        first_noisy = first_exploring_step(len(parameters), eta, explore_steps)
        for k, (t, a, a_prev, sigma) in enumerate(parameters):
            eps, decision = self.head(x, torch.full((b,), float(t), device=device, dtype=dtype), cond)
            mean, _ = ddim_mean(x, eps, a, a_prev, sigma)
            if k == len(parameters) - 1:
                unscaled = mean
                mean = self.head.scale_speed(mean, cond, speed_log_noise)
            if eta == 0 and explore_std > 0 and k >= first_noisy:
                std = explore_std
                noise = torch.randn(shape, generator=generator, device=device, dtype=dtype).clamp(
                    -noise_clip, noise_clip
                )
                step_factor = speed_scaled_factor(factor, mean, explore_speed_std / std)
                x = mean + std * (noise if step_factor is None else correlated(noise, step_factor))
            elif eta == 0:
                x, std = mean, 0.0
            else:
                std = max(sigma, std_floor)
                noise = torch.randn(shape, generator=generator, device=device, dtype=dtype).clamp(
                    -noise_clip, noise_clip
                )
                x = mean + std * noise
            chain.append(x)
            stds.append(std)
        final = x.clamp(-1.0, 1.0)
        return {
            "chain": torch.stack(chain, dim=1),
            "plans": denormalize_trajectory(final),
            "decision": decision,
            "std": torch.tensor(stds, dtype=dtype),
            "unscaled": unscaled,
        }

    def chain_log_prob(
        self,
        cond: dict[str, torch.Tensor],
        chain: torch.Tensor,
        eta: float = 1.0,
        std_floor: float = 0.1,
        explore_length: float = 0.0,
        explore_steps: int | None = None,
        explore_speed_std: float = 0.0,
    ) -> torch.Tensor:
        """Per-step log-probs [B, K] of a stored chain under the current network: each transition
        x_k -> x_{k+1} is N(mu_theta(x_k, t_k), max(sigma_k, floor)), clamped, averaged over 8 x 3;
        with eta = 0 the exploration Gaussian `sample` drew from (std `std_floor`, correlated along the
        poses if `explore_length` > 0, with the speed scaling of `explore_speed_std`;
        `exploration_log_prob`), the steps before the last `explore_steps` deterministic (log-prob 0)."""
        b = chain.shape[0]
        factor = smooth_noise_factor(explore_length).to(chain) if explore_length > 0 else None
        out = []
        parameters = self.schedule.step_parameters(eta)
        first_noisy = first_exploring_step(len(parameters), eta, explore_steps)
        for k, (t, a, a_prev, sigma) in enumerate(parameters):
            if k < first_noisy:
                out.append(torch.zeros(b, device=chain.device, dtype=chain.dtype))
                continue
            x = chain[:, k]
            eps, _ = self.head(x, torch.full((b,), float(t), device=x.device, dtype=x.dtype), cond)
            mean, _ = ddim_mean(x, eps, a, a_prev, sigma)
            if k == len(parameters) - 1:
                mean = self.head.scale_speed(mean, cond)
            if eta > 0:
                out.append(gaussian_log_prob(chain[:, k + 1], mean, max(sigma, std_floor)))
            else:
                step_factor = speed_scaled_factor(factor, mean, explore_speed_std / std_floor)
                out.append(exploration_log_prob(chain[:, k + 1], mean, std_floor, step_factor))
        return torch.stack(out, dim=1)

    # --- Policy -----------------------------------------------------------------------------------
    @property
    def observation_config(self) -> ObservationConfig:
        return ObservationConfig(**self.config.observation)

    def fingerprint(self) -> dict:
        return {
            "class": qualified_name(type(self)),
            "config": dataclasses.asdict(self.config),
            "weights_sha256": weights_digest(self.state_dict()),
        }

    @contextmanager
    def _evaluating(self):
        """Eval mode for the duration of a call, then back to the caller's mode."""
        was_training = self.training
        self.eval()
        try:
            yield
        finally:
            self.train(was_training)

    @torch.no_grad()
    def plan(
        self, obs_batch: ObsBatch, scenes: Sequence[Scene] | None = None, eta: float = 0.0, seed: int | None = None
    ) -> np.ndarray:
        batch_size(obs_batch)
        generator = None if seed is None else torch.Generator().manual_seed(seed)
        with self._evaluating():
            out = self.sample(self.encode(self.tensors(obs_batch)), eta=eta, generator=generator)
        return out["plans"].double().cpu().numpy()

    @torch.no_grad()
    def plan_samples(self, obs_batch: ObsBatch, seeds: Sequence[int | None]) -> np.ndarray:
        """[B, len(seeds), 8, 3]: per seed, `plan(obs_batch, eta=1, seed=s)` (None: the deterministic
        plan, eta 0), the observation encoded once for all of them (the same plans as separate calls)."""
        batch_size(obs_batch)
        with self._evaluating():
            cond = self.encode(self.tensors(obs_batch))
            plans = [
                self.sample(
                    cond,
                    eta=0.0 if seed is None else 1.0,
                    generator=None if seed is None else torch.Generator().manual_seed(seed),
                )["plans"]
                for seed in seeds
            ]
        return torch.stack(plans, dim=1).double().cpu().numpy()

    @torch.no_grad()
    def features(self, obs_batch: ObsBatch) -> dict[str, np.ndarray]:
        """The representations the analyses compare: the mean backbone token [B, d] and the decision
        feature (the head's output before the action MLP, last DDIM step, eta = 0) [B, 8, 512]; and
        the plans of that chain [B, 8, 3] (the same as `plan`)."""
        with self._evaluating():
            cond = self.encode(self.tensors(obs_batch))
            out = self.sample(cond, eta=0.0)
        return {
            "backbone": cond["backbone_pooled"].cpu().numpy(),
            "decision": out["decision"].cpu().numpy(),
            "plans": out["plans"].double().cpu().numpy(),
        }

    def with_speed_scale(self, decel_limit: float = 0.0) -> DiffusionPlanner:
        """This planner with a learnt speed scale in its head (`DiTConfig.speed_scale`, eased within
        `decel_limit` m/s² if > 0: `speed_decel_limit`), starting at 1: the same plans (to rounding
        when eased), one more head parameter; itself if it has one already."""
        if self.head.speed_log_scale is not None:
            return self
        config = dataclasses.replace(
            self.config,
            head_overrides={**self.config.head_overrides, "speed_scale": True, "speed_decel_limit": float(decel_limit)},
        )
        planner = type(self)(config).to(self.alphas_cumprod.device)
        missing, unexpected = planner.load_state_dict(self.state_dict(), strict=False)
        assert missing == ["head.speed_log_scale"] and not unexpected, (missing, unexpected)
        planner.train(self.training)
        return planner

    def trainable_parameters(self):
        return [p for p in self.parameters() if p.requires_grad]

    # --- persistence -----------------------------------------------------------------------------
    def save(self, folder: str | Path) -> Path:
        from safetensors.torch import save_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().contiguous() for k, v in self.state_dict().items()}
        with atomic_path(folder / "model.safetensors", suffix=".safetensors") as tmp:
            save_file(state, str(tmp))
        write_json(folder / "config.json", dataclasses.asdict(self.config))
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> DiffusionPlanner:
        from safetensors.torch import load_file

        folder = Path(folder)
        for name in ("config.json", "model.safetensors"):
            if not (folder / name).exists():
                raise FileNotFoundError(f"{folder / name} is missing: not a saved DiffusionPlanner")
        try:
            fields = json.loads((folder / "config.json").read_text())
            config = PlannerConfig(**fields)
        except (ValueError, TypeError) as error:  # not JSON, or fields PlannerConfig does not have
            raise PlannerLoadError(f"{folder / 'config.json'}: not a DiffusionPlanner config ({error})") from None
        if config.observation_version != OBSERVATION_VERSION or "observation_version" not in fields:
            raise PlannerLoadError(
                f"{folder / 'config.json'}: trained on observation version {fields.get('observation_version', 1)}, "
                f"this build gives version {OBSERVATION_VERSION} (agent history and its BEV channels); retrain it"
            )
        planner = cls(config)
        try:
            planner.load_state_dict(load_file(str(folder / "model.safetensors")))
        except Exception as error:  # safetensors' own error type, or torch's RuntimeError for weights of another shape
            raise PlannerLoadError(
                f"{folder / 'model.safetensors'}: cannot load the weights ({type(error).__name__}: {error})"
            ) from None
        return planner
