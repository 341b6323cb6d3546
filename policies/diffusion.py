"""The diffusion maths of the ReCogDrive planner (ReCogDrive, arXiv:2506.08052, sections 3.2-3.3): the iDDPM cosine
schedule, trajectory normalisation, and DDIM steps with eta whose per-step Gaussians are what RL
needs (sampling and log-prob share one function, so they cannot drift apart).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

TRAJ_LOW = torch.tensor([-1.57, -19.68, -1.67])  # x, y, heading (ReCogDrive's norm_odo)
TRAJ_RANGE = torch.tensor([66.74, 42.0, 3.53])


def normalize_trajectory(plans: torch.Tensor) -> torch.Tensor:
    """[..., 8, 3] metres / radians -> [-1, 1] per channel."""
    return 2.0 * (plans - TRAJ_LOW.to(plans)) / TRAJ_RANGE.to(plans) - 1.0


def denormalize_trajectory(x: torch.Tensor) -> torch.Tensor:
    return (x + 1.0) * 0.5 * TRAJ_RANGE.to(x) + TRAJ_LOW.to(x)


def scale_positions(x: torch.Tensor, scale: torch.Tensor | float) -> torch.Tensor:
    """x [..., 8, 3] normalised with the plan's positions (x, y in metres, the ego at the origin)
    multiplied by `scale`, headings kept: the plan shrunk toward the ego (s < 1, slower) or
    stretched, as `experiments.speed_scale` scales plans; s x_n + (s - 1)(1 + 2 low / range) per
    channel, so that s = 1 gives x bit for bit."""
    shift = 1.0 + 2.0 * TRAJ_LOW[:2].to(x) / TRAJ_RANGE[:2].to(x)
    return torch.cat([scale * x[..., :2] + (scale - 1.0) * shift, x[..., 2:]], dim=-1)


PLAN_DT = 0.5  # s between the plan's poses


def comfort_scaled_plans(
    plans: torch.Tensor, scale: torch.Tensor | float, ego_speed: torch.Tensor, decel_limit: float
) -> torch.Tensor:
    """plans [N, 8, 3] (metres, the ego at the origin) driven along the same path at `scale` times
    their speed, with the change of pace eased: each 0.5 s segment's speed is s v_k clipped to within
    `decel_limit` m/s² of the previous segment's new speed (the ego's `ego_speed` [N] before the
    first), unless the plan itself changes speed faster there.

    Why: scaling every position by s (`scale_positions`) brakes at once; NAVSIM's LQR tracker chases
    the speed 1 s ahead, so a plan that already brakes hard is pushed past nuPlan's -4.05 m/s² comfort
    bound and v2 history comfort (HC) fails. Eased this way, a plan never brakes (or speeds up) harder
    than it did, and the slowdown sets in at most `decel_limit`. Differentiable in plans and s."""
    n = plans.shape[0]
    origin = plans.new_zeros(n, 1, 3)
    points = torch.cat([origin, plans], dim=1)  # [N, 9, 3]; heading 0 at the ego
    segment = torch.linalg.vector_norm(points[:, 1:, :2] - points[:, :-1, :2], dim=-1)  # [N, 8]
    speed = segment / PLAN_DT
    previous, paced = ego_speed.to(plans), []
    for k in range(plans.shape[1]):  # the first segment's mean speed lies a quarter of a step past the ego's
        room = decel_limit * (PLAN_DT / 2 if k == 0 else PLAN_DT)
        low = torch.minimum(speed[:, k], previous - room)
        high = torch.maximum(speed[:, k], previous + room)
        previous = torch.maximum(torch.minimum(scale * speed[:, k], high), low)
        paced.append(previous)
    distance = torch.cumsum(torch.stack(paced, dim=1) * PLAN_DT, dim=1)  # [N, 8] arc length of each new pose
    along = torch.cumsum(segment, dim=1)  # arc length of each old pose
    # the segment each new pose falls in
    first = torch.searchsorted(along.detach().contiguous(), distance.detach().contiguous())
    last = torch.searchsorted(along.detach().contiguous(), distance.detach().contiguous(), right=True)
    # a new pose exactly at several old ones (a standstill: zero-length segments) takes the one of its own
    # index among them
    own = torch.arange(plans.shape[1], device=plans.device).expand(n, -1)
    index = torch.where(last > first, torch.minimum(torch.maximum(own, first), last - 1), first).clamp(
        max=plans.shape[1] - 1
    )
    start = torch.gather(torch.cat([segment.new_zeros(n, 1), along], dim=1), 1, index)
    length = torch.gather(segment, 1, index)
    fraction = torch.where(length < 1e-6, 1.0, (distance - start) / length.clamp(min=1e-6))[
        ..., None
    ]  # > 1 only past the path's end: extended straight
    before = torch.gather(points, 1, index[..., None].expand(-1, -1, 3))
    after = torch.gather(points, 1, (index + 1)[..., None].expand(-1, -1, 3))
    xy = before[..., :2] + fraction * (after[..., :2] - before[..., :2])
    heading = before[..., 2:] + fraction.clamp(max=1.0) * (after[..., 2:] - before[..., 2:])
    return torch.cat([xy, heading], dim=-1)


def cosine_alphas_cumprod(steps: int = 100, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """iDDPM's cosine schedule: alpha-bar [steps] (float64), betas clipped at 0.999."""
    t = torch.arange(steps + 1, dtype=torch.float64) / steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    betas = torch.clamp(1 - f[1:] / f[:-1], max=max_beta)
    return torch.cumprod(1 - betas, dim=0)


@dataclass(frozen=True)
class DDIMSchedule:
    """DDIM over `inference_steps` of a `train_steps` cosine schedule (t = 80, 60, 40, 20, 0 for 5/100)."""

    train_steps: int = 100
    inference_steps: int = 5

    def __post_init__(self):
        if not 1 <= self.inference_steps <= self.train_steps:
            raise ValueError(f"inference_steps must be in [1, {self.train_steps}], got {self.inference_steps}")

    @property
    def alphas_cumprod(self) -> torch.Tensor:
        return cosine_alphas_cumprod(self.train_steps)

    @property
    def timesteps(self) -> list[int]:
        stride = self.train_steps // self.inference_steps
        return list(range(0, self.train_steps, stride))[: self.inference_steps][::-1]

    def step_parameters(self, eta: float) -> list[tuple[int, float, float, float]]:
        """Per DDIM step: (t, alpha_bar_t, alpha_bar_prev, sigma) as DPPO computes them."""
        ac = self.alphas_cumprod
        times = self.timesteps
        out = []
        for i, t in enumerate(times):
            a = float(ac[t])
            a_prev = float(ac[times[i + 1]]) if i + 1 < len(times) else 1.0
            sigma = eta * math.sqrt(max((1 - a_prev) / (1 - a) * (1 - a / a_prev), 0.0))
            out.append((t, a, a_prev, sigma))
        return out


def ddim_mean(
    x_t: torch.Tensor, eps: torch.Tensor, a: float, a_prev: float, sigma: float, clip: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """DDIM posterior mean with x0 clamped to [-clip, clip] and eps re-derived from it; also x0."""
    x0 = ((x_t - math.sqrt(1 - a) * eps) / math.sqrt(a)).clamp(-clip, clip)
    eps = (x_t - math.sqrt(a) * x0) / math.sqrt(1 - a)
    direction = math.sqrt(max(1 - a_prev - sigma**2, 0.0)) * eps
    return math.sqrt(a_prev) * x0 + direction, x0


def first_exploring_step(steps: int, eta: float, explore_steps: int | None) -> int:
    """Index of the first DDIM step that draws noise: every step with eta > 0 (ReCogDrive), the last
    `explore_steps` of the deterministic chain otherwise (None: all): `sample` and
    `chain_log_prob` must agree on it, or the log-prob is that of another policy."""
    return 0 if eta > 0 or explore_steps is None else steps - explore_steps


def smooth_noise_factor(length: float, poses: int = 8) -> torch.Tensor:
    """Cholesky factor [poses, poses] of a squared-exponential kernel over the waypoint index with
    correlation length `length` (unit marginal variance): noise L @ z moves a plan smoothly (a
    different speed profile or lateral offset) instead of jittering each pose, which breaks
    comfort in almost every sample."""
    index = torch.arange(poses, dtype=torch.float64)
    kernel = torch.exp(-((index[:, None] - index[None]) ** 2) / (2 * length**2)) + 1e-3 * torch.eye(
        poses, dtype=torch.float64
    )
    return torch.linalg.cholesky(kernel / kernel.diagonal().max()).float()


def speed_scaled_factor(factor: torch.Tensor | None, mean: torch.Tensor, ratio: float) -> torch.Tensor | None:
    """Per-sample factors [B, 3, 8, 8] of the exploration covariance: L L^T on every channel plus, on
    x, ratio^2 u u^T with u = d x_normalised / d s, the direction in which all of the plan's
    longitudinal positions (metres ahead of the ego) scale by a common s = 1 + N(0, (ratio std)^2):
    a slower or faster speed profile (braking, pressing on), which the pose noise (~1 m at std 0.03)
    never reaches. With ratio 0 the factor is returned as it is (None: white noise)."""
    if ratio == 0:
        return factor
    base = (torch.eye(mean.shape[-2]) if factor is None else factor).to(mean)
    covariance = (base @ base.T).expand(mean.shape[0], 3, -1, -1).clone()
    u = 2.0 * denormalize_trajectory(mean.detach())[..., 0] / float(TRAJ_RANGE[0])  # [B, 8]
    covariance[:, 0] += ratio**2 * u[:, :, None] * u[:, None, :]
    return torch.linalg.cholesky(covariance)


def correlated(noise: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """L z per channel: noise [B, 8, 3] under one factor [8, 8] or per-sample factors [B, 3, 8, 8]."""
    if factor.dim() == 2:
        return factor @ noise
    return (factor @ noise.transpose(1, 2).unsqueeze(-1)).squeeze(-1).transpose(1, 2)


def exploration_log_prob(
    x: torch.Tensor, mean: torch.Tensor, std: float, factor: torch.Tensor | None = None, min_quadratic: float = -8.0
) -> torch.Tensor:
    """Log-density of x [B, 8, 3] under N(mean, std^2 L L^T) per channel (L = `factor` [8, 8] or
    per-sample [B, 3, 8, 8], identity if None), averaged per element -> [B]. Only the quadratic part
    is clamped (at an average |z| of 4): DPPO's clamp of the whole density to [-5, 2] assumes std >=
    0.1; at std 0.03 the density's peak (2.6) lies above 2 and the clamp zeroes the gradient of every
    sample near the mean."""
    residual = ((x - mean) / std).transpose(-2, -1)  # [B, 3, 8]
    if factor is None:
        white, log_det = residual, 0.0
    else:
        white = torch.linalg.solve_triangular(factor.to(x), residual.unsqueeze(-1), upper=False).squeeze(-1)
        diagonal = torch.log(factor.diagonal(dim1=-2, dim2=-1)).to(x)  # [8] or [B, 3, 8]
        log_det = diagonal.sum() / x.shape[-2] if factor.dim() == 2 else diagonal.sum(dim=(-2, -1)) / (3 * x.shape[-2])
    quadratic = (-0.5 * white**2).mean(dim=(-2, -1)).clamp(min=min_quadratic)
    return quadratic - log_det - math.log(std) - 0.5 * math.log(2 * math.pi)


def gaussian_log_prob(
    x: torch.Tensor, mean: torch.Tensor, std: float | torch.Tensor, clamp: tuple[float, float] = (-5.0, 2.0)
) -> torch.Tensor:
    """Element-wise Gaussian log-density, clamped (DPPO / ReCogDrive), averaged over [8, 3] -> [B]."""
    std = torch.as_tensor(std, dtype=x.dtype, device=x.device)
    log_prob = -((x - mean) ** 2) / (2 * std**2) - torch.log(std) - 0.5 * math.log(2 * math.pi)
    return log_prob.clamp(*clamp).mean(dim=(-2, -1))


def scaled_plans(
    plans: np.ndarray, scale: float, ego_speed: np.ndarray | None = None, decel_limit: float = 0.0
) -> np.ndarray:
    """[N, 8, 3] plans with x, y multiplied by `scale` (the ego sits at the origin), headings kept; or,
    with `decel_limit` > 0, driven along their path at `scale` times their pace, the change eased in
    within `decel_limit` m/s² of the ego's speed [N] (`comfort_scaled_plans`, the eased scale a
    head can learn)."""
    if not np.isfinite(scale) or scale < 0:
        raise ValueError(f"speed scale must be a finite number >= 0, got {scale!r}")
    if decel_limit > 0:
        if ego_speed is None:
            raise ValueError("an eased speed scale starts from the ego's speed: give ego_speed")
        eased = comfort_scaled_plans(
            torch.as_tensor(np.asarray(plans, dtype=np.float64)),
            scale,
            torch.as_tensor(ego_speed, dtype=torch.float64),
            decel_limit,
        )
        return eased.numpy()
    out = np.array(plans, dtype=np.float64, copy=True)
    out[..., :2] *= scale
    return out
