"""The Shared--Unique sparse autoencoder of the paper's RQ1 (appendix "Full objective"): for paired
features (x, y) of the same scenes, shared latents z_s that must be interchangeable across
branches and unique latents z_u per branch, decoded additively.

Loss = l_rec L_rec + l_sh L_sh + l_cross L_cross + l_vic (alpha L_inv + beta L_var + gamma L_cov)
+ l_ort L_ort + l_sp L_sp, every term as the paper writes it. The paper leaves the weights, the
VICReg margin and the latent sizes open; `SAEConfig` fixes them (documented defaults) and exposes
them. `use_raw_mse=True` computes the reconstruction terms on the centred raw features instead of the
z-scored ones (so high-variance dimensions weigh more); metrics are always in standardised space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from navplan.evaluation.representation import linear_cka


@dataclass(frozen=True)
class SAEConfig:
    shared_dim: int = 16
    unique_dim: int = 16
    hidden: int = 128
    rec_weight: float = 1.0
    shared_weight: float = 1.0
    cross_weight: float = 1.0
    """The paper sweeps {0, 0.1, 0.2, 0.5, 1.0}; 1.0 (with vic_weight 1.0) separated planted factors best."""
    vic_weight: float = 1.0
    vic_alpha: float = 1.0
    vic_beta: float = 1.0
    vic_gamma: float = 0.04
    margin: float = 1.0
    """nu of the variance hinge."""
    ort_weight: float = 1.0
    sparsity_weight: float = 1e-3
    use_raw_mse: bool = False
    epochs: int = 300
    batch_size: int = 256
    lr: float = 1e-3
    seed: int = 0


def _mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(d_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, d_out)
    )


def _cov(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a - a.mean(0)).T @ (b - b.mean(0)) / (len(a) - 1)


def _bn(z: torch.Tensor) -> torch.Tensor:
    return (z - z.mean(0)) / (z.std(0) + 1e-6)


class SharedUniqueSAE(nn.Module):
    def __init__(self, dx: int, dy: int, config: SAEConfig = SAEConfig()):
        super().__init__()
        self.config = config
        c = config
        self.fs_x, self.fu_x = _mlp(dx, c.hidden, c.shared_dim), _mlp(dx, c.hidden, c.unique_dim)
        self.fs_y, self.fu_y = _mlp(dy, c.hidden, c.shared_dim), _mlp(dy, c.hidden, c.unique_dim)
        self.ws_x, self.wu_x = nn.Linear(c.shared_dim, dx, bias=False), nn.Linear(c.unique_dim, dx, bias=False)
        self.ws_y, self.wu_y = nn.Linear(c.shared_dim, dy, bias=False), nn.Linear(c.unique_dim, dy, bias=False)
        self.b_x, self.b_y = nn.Parameter(torch.zeros(dx)), nn.Parameter(torch.zeros(dy))

    def latents(self, x, y):
        return self.fs_x(x), self.fu_x(x), self.fs_y(y), self.fu_y(y)

    def reconstructions(self, x, y) -> dict[str, torch.Tensor]:
        zsx, zux, zsy, zuy = self.latents(x, y)
        return {
            "x": self.ws_x(zsx) + self.wu_x(zux) + self.b_x,
            "y": self.ws_y(zsy) + self.wu_y(zuy) + self.b_y,
            "x_s": self.ws_x(zsx) + self.b_x,
            "y_s": self.ws_y(zsy) + self.b_y,
            "x_cross": self.ws_x(zsy) + self.b_x,
            "y_cross": self.ws_y(zsx) + self.b_y,
            "x_mix": self.ws_x(zsy) + self.wu_x(zux) + self.b_x,
            "y_mix": self.ws_y(zsx) + self.wu_y(zuy) + self.b_y,
            "zsx": zsx,
            "zux": zux,
            "zsy": zsy,
            "zuy": zuy,
        }

    def loss(self, x, y, scale_x=None, scale_y=None) -> dict[str, torch.Tensor]:
        """Every term; `scale_*` (per-dimension std) turn the MSEs into raw-space MSEs (use_raw_mse)."""
        c = self.config
        r = self.reconstructions(x, y)

        def mse(estimate, target, scale):
            error = estimate - target if scale is None else (estimate - target) * scale
            return (error**2).mean()

        terms = {
            "rec": mse(r["x"], x, scale_x) + mse(r["y"], y, scale_y),
            "sh": mse(r["x_s"], x, scale_x) + mse(r["y_s"], y, scale_y),
            "cross": mse(r["x_cross"], x, scale_x) + mse(r["y_cross"], y, scale_y),
        }
        zsx, zux, zsy, zuy = r["zsx"], r["zux"], r["zsy"], r["zuy"]
        inv = ((_bn(zsx) - _bn(zsy)) ** 2).sum() / len(x)
        var = sum(torch.clamp(c.margin - z.std(0), min=0).pow(2).mean() for z in (zsx, zsy))
        cov = 0.0
        for z in (zsx, zsy):
            m = _cov(z, z)
            cov = cov + (m - torch.diag(torch.diag(m))).pow(2).sum() / z.shape[1]
        terms["vic"] = c.vic_alpha * inv + c.vic_beta * var + c.vic_gamma * cov
        terms["ort"] = _cov(zsx, zux).pow(2).sum() + _cov(zsy, zuy).pow(2).sum()
        terms["sp"] = zux.abs().sum() / len(x) + zuy.abs().sum() / len(x)
        terms["total"] = (
            c.rec_weight * terms["rec"]
            + c.shared_weight * terms["sh"]
            + c.cross_weight * terms["cross"]
            + c.vic_weight * terms["vic"]
            + c.ort_weight * terms["ort"]
            + c.sparsity_weight * terms["sp"]
        )
        return terms


@dataclass
class Standardizer:
    """Per-dimension z-scoring with training-split statistics (the paper's preprocessing)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> Standardizer:
        return cls(x.mean(0), x.std(0) + 1e-8)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean) / self.std


def train_sae(
    x: np.ndarray, y: np.ndarray, config: SAEConfig = SAEConfig()
) -> tuple[SharedUniqueSAE, Standardizer, Standardizer]:
    """Fit on paired training features [N, dx], [N, dy]; returns the SAE and both standardisers."""
    torch.manual_seed(config.seed)
    sx, sy = Standardizer.fit(x), Standardizer.fit(y)
    tx, ty = (torch.as_tensor(s(a), dtype=torch.float32) for s, a in ((sx, x), (sy, y)))
    scale_x = torch.as_tensor(sx.std, dtype=torch.float32) if config.use_raw_mse else None
    scale_y = torch.as_tensor(sy.std, dtype=torch.float32) if config.use_raw_mse else None
    model = SharedUniqueSAE(x.shape[1], y.shape[1], config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    n = len(tx)
    for epoch in range(config.epochs):
        order = torch.as_tensor(np.random.default_rng([config.seed, epoch]).permutation(n))
        for i in range(0, n, config.batch_size):
            idx = order[i : i + config.batch_size]
            if len(idx) < 4:
                continue
            loss = model.loss(tx[idx], ty[idx], scale_x, scale_y)["total"]
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    return model.eval(), sx, sy


def _r2(estimate: np.ndarray, target: np.ndarray) -> float:
    return float(1 - np.mean((estimate - target) ** 2) / np.mean((target - target.mean(0)) ** 2))


@torch.no_grad()
def _reconstructions(model: SharedUniqueSAE, xs: np.ndarray, ys: np.ndarray) -> dict[str, np.ndarray]:
    out = model.reconstructions(torch.as_tensor(xs, dtype=torch.float32), torch.as_tensor(ys, dtype=torch.float32))
    return {k: v.numpy() for k, v in out.items()}


def _reconstruction_r2(r: dict[str, np.ndarray], xs: np.ndarray, ys: np.ndarray) -> dict[str, float]:
    out = {}
    for name, target in (("x", xs), ("y", ys)):
        out[f"r2_full_{name}"] = _r2(r[name], target)
        out[f"r2_shared_{name}"] = _r2(r[f"{name}_s"], target)
        out[f"r2_cross_{name}"] = _r2(r[f"{name}_cross"], target)
        out[f"gap_{name}"] = out[f"r2_shared_{name}"] - out[f"r2_cross_{name}"]
    return out


def reconstruction_r2(model: SharedUniqueSAE, sx: Standardizer, sy: Standardizer, x: np.ndarray, y: np.ndarray) -> dict:
    """R2 full / shared / cross per branch and the self-cross gap, in standardised space (the part of
    `sae_metrics` without its CKAs and attribution)."""
    xs, ys = sx(x), sy(y)
    return _reconstruction_r2(_reconstructions(model, xs, ys), xs, ys)


@torch.no_grad()
def sae_metrics(model: SharedUniqueSAE, sx: Standardizer, sy: Standardizer, x: np.ndarray, y: np.ndarray) -> dict:
    """R2 full / shared / cross per branch, the self-cross gap, shared-space CKA, original-space CKA,
    and the output-space variance attribution, in standardised space."""
    xs, ys = sx(x), sy(y)
    r = _reconstructions(model, xs, ys)
    out = _reconstruction_r2(r, xs, ys)
    out["cka_shared"] = linear_cka(r["zsx"], r["zsy"])
    out["cka_original"] = linear_cka(xs, ys)
    out["attribution"] = variance_attribution(model, xs, ys)
    return out


@torch.no_grad()
def contributions(model: SharedUniqueSAE, xs: np.ndarray, ys: np.ndarray) -> dict[str, np.ndarray]:
    """Additive decoder contributions x_s, x_u, y_s, y_u (standardised inputs)."""
    tx, ty = torch.as_tensor(xs, dtype=torch.float32), torch.as_tensor(ys, dtype=torch.float32)
    zsx, zux, zsy, zuy = model.latents(tx, ty)
    return {
        "x_s": model.ws_x(zsx).numpy(),
        "x_u": model.wu_x(zux).numpy(),
        "y_s": model.ws_y(zsy).numpy(),
        "y_u": model.wu_y(zuy).numpy(),
    }


def energies(
    model: SharedUniqueSAE, sx: Standardizer, sy: Standardizer, x: np.ndarray, y: np.ndarray
) -> dict[str, np.ndarray]:
    """Squared-l2 energies per scene E^s, E^u of each branch: the inputs of the rule-based gates."""
    parts = contributions(model, sx(x), sy(y))
    return {k: np.sum(v**2, axis=1) for k, v in parts.items()}


def variance_attribution(model: SharedUniqueSAE, xs: np.ndarray, ys: np.ndarray) -> dict[str, float]:
    """Var(x) = Var(x_s) + Var(x_u) + 2 Cov(x_s, x_u) + Var(residual), as fractions of Var(x)."""
    parts = contributions(model, xs, ys)
    out = {}
    for name, target in (("x", xs), ("y", ys)):
        s, u = parts[f"{name}_s"], parts[f"{name}_u"]
        bias = (model.b_x if name == "x" else model.b_y).detach().numpy()
        residual = target - (s + u + bias)
        total = np.sum(np.var(target, axis=0))
        cov = np.sum(np.mean((s - s.mean(0)) * (u - u.mean(0)), axis=0))
        out.update(
            {
                f"{name}_shared": float(np.sum(np.var(s, axis=0)) / total),
                f"{name}_unique": float(np.sum(np.var(u, axis=0)) / total),
                f"{name}_cov": float(2 * cov / total),
                f"{name}_residual": float(np.sum(np.var(residual, axis=0)) / total),
            }
        )
    return out


HELD_OUT = 0.2  # share of the scenes the SAE never sees in training; its metrics are measured there


def held_out_split(n: int, fraction: float = HELD_OUT, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(fit rows, held-out rows) of n paired scenes, a seeded random split, each sorted."""
    if n < 20:
        raise ValueError(f"the SAE needs at least 20 scenes to hold some out, got {n}")
    order = np.random.default_rng([seed, n]).permutation(n)
    cut = max(2, int(round(fraction * n)))
    return np.sort(order[cut:]), np.sort(order[:cut])


def shuffled_control(
    x: np.ndarray,
    y: np.ndarray,
    config: SAEConfig = SAEConfig(),
    fit: np.ndarray | None = None,
    held_out: np.ndarray | None = None,
) -> dict:
    """Retrain on randomly re-paired (x, y) and report the same metrics (pairing-dependence check):
    fitted on the `fit` rows and measured on the `held_out` rows (all rows for both by default),
    each side re-paired by its own shuffle."""
    if held_out is not None and fit is None:
        raise ValueError("shuffled_control: held_out rows need the fit rows too (else it trains on them)")
    rng = np.random.default_rng(config.seed + 1)
    fit = np.arange(len(x)) if fit is None else fit
    fit_y = y[fit][rng.permutation(len(fit))]
    model, sx, sy = train_sae(x[fit], fit_y, config)
    if held_out is None:
        return sae_metrics(model, sx, sy, x[fit], fit_y)
    return sae_metrics(model, sx, sy, x[held_out], y[held_out][rng.permutation(len(held_out))])


def sweep(
    x: np.ndarray,
    y: np.ndarray,
    base: SAEConfig = SAEConfig(),
    cross_weights=(0.0, 0.1, 0.2, 0.5, 1.0),
    fit: np.ndarray | None = None,
    held_out: np.ndarray | None = None,
) -> list[dict]:
    """The paper's sweep over use_raw_mse x cross_weight: each SAE trained on the `fit` rows and
    measured on the `held_out` rows (all rows for both by default)."""
    from dataclasses import replace

    fit = np.arange(len(x)) if fit is None else fit
    held_out = fit if held_out is None else held_out
    rows = []
    for raw in (False, True):
        for weight in cross_weights:
            config = replace(base, use_raw_mse=raw, cross_weight=weight)
            model, sx, sy = train_sae(x[fit], y[fit], config)
            metrics = sae_metrics(model, sx, sy, x[held_out], y[held_out])
            metrics.pop("attribution")
            rows.append({"use_raw_mse": raw, "cross_weight": weight, **metrics})
    return rows
