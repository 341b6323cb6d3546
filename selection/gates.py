"""Representation-only gates (the paper's appendix on gating): rule-based gates from the shared /
unique SAE energies of both branches, and learned gates on [x; y; x - y] features. A gate returns
True where it picks the slow (VLM) branch."""

from __future__ import annotations

import numpy as np

EPS = 1e-8
KAPPA = 5.0
TAUS = (0.5, 0.6, 0.7, 0.8, 0.9)


def indicators(shared: np.ndarray, unique: np.ndarray) -> dict[str, np.ndarray]:
    """r_u, r_s, u and d of one branch from its energies E_s = |x_s|^2 and E_u = |x_u|^2 [N]."""
    total = shared + unique
    return {
        "r_u": unique / (total + EPS),
        "r_s": shared / (total + EPS),
        "u": unique / (shared + EPS),
        "d": shared / (total + EPS),
    }


def more_unique_wins(slow: dict, fast: dict) -> np.ndarray:
    return (slow["u"] - fast["u"]) > 0


def shared_dominant(slow: dict, fast: dict, tau: float) -> np.ndarray:
    d_bar = (slow["d"] + fast["d"]) / 2
    s = np.where(d_bar > tau, slow["r_s"] - fast["r_s"], slow["u"] - fast["u"])
    return s > 0


def smoothed_shared_dominant(slow: dict, fast: dict, tau: float, kappa: float = KAPPA) -> np.ndarray:
    d_bar = (slow["d"] + fast["d"]) / 2
    w = 1.0 / (1.0 + np.exp(-kappa * (d_bar - tau)))
    return (w * (slow["r_s"] - fast["r_s"]) + (1 - w) * (slow["u"] - fast["u"])) > 0


def fast_prior_fallback(slow: dict, fast: dict, tau: float, tau_strong: float, kappa: float = KAPPA) -> np.ndarray:
    """Default to the fast branch; the slow one only where strongly shared-dominant and s3 > 0.
    The paper leaves tau_strong open: it is chosen on validation data and reported."""
    d_bar = (slow["d"] + fast["d"]) / 2
    return (d_bar > tau_strong) & smoothed_shared_dominant(slow, fast, tau, kappa)


def pair_features(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """[x; y; x - y] per scene."""
    return np.concatenate([x, y, x - y], axis=1)


def learned_gate(kind: str, seed: int = 0):
    """An unfitted scikit-learn gate: "random_forest", "gradient_boosting" or "mlp"."""
    from sklearn.ensemble import GradientBoostingClassifier, RandomForestClassifier
    from sklearn.neural_network import MLPClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if kind == "random_forest":
        return RandomForestClassifier(n_estimators=200, random_state=seed, n_jobs=1)
    if kind == "gradient_boosting":
        return GradientBoostingClassifier(random_state=seed)
    if kind == "mlp":
        return make_pipeline(
            StandardScaler(),
            MLPClassifier(hidden_layer_sizes=(128, 64), random_state=seed, max_iter=500, early_stopping=True),
        )
    raise ValueError(f"unknown gate {kind!r}; known: random_forest, gradient_boosting, mlp")


class AttentionGate:
    """Token-aware gate: a self-attention encoder over the slow branch's tokens, cross-attention
    with the fast branch's global feature as the query, an MLP head (BCE). `fit` / `predict` like
    the scikit-learn gates; inputs are (slow tokens [N, L, d], fast feature [N, e])."""

    def __init__(self, width: int = 64, heads: int = 4, epochs: int = 30, lr: float = 1e-3, seed: int = 0):
        self.width, self.heads, self.epochs, self.lr, self.seed = width, heads, epochs, lr, seed
        self.model = None

    def _build(self, token_dim: int, feature_dim: int):
        import torch
        from torch import nn

        class Net(nn.Module):
            def __init__(s):
                super().__init__()
                s.tokens = nn.Linear(token_dim, self.width)
                s.query = nn.Linear(feature_dim, self.width)
                s.encoder = nn.TransformerEncoder(
                    nn.TransformerEncoderLayer(self.width, self.heads, 2 * self.width, 0.0, batch_first=True),
                    1,
                    enable_nested_tensor=False,
                )
                s.cross = nn.MultiheadAttention(self.width, self.heads, batch_first=True)
                s.head = nn.Sequential(
                    nn.LayerNorm(self.width), nn.Linear(self.width, self.width), nn.GELU(), nn.Linear(self.width, 1)
                )

            def forward(s, tokens, feature):
                keys = s.encoder(s.tokens(tokens))
                attended, _ = s.cross(s.query(feature)[:, None], keys, keys)
                return s.head(attended[:, 0]).squeeze(-1)

        torch.manual_seed(self.seed)
        return Net()

    def fit(self, inputs, labels):
        import torch

        tokens, feature = (torch.as_tensor(np.asarray(a), dtype=torch.float32) for a in inputs)
        y = torch.as_tensor(np.asarray(labels), dtype=torch.float32)
        self.model = self._build(tokens.shape[-1], feature.shape[-1])
        optimizer = torch.optim.AdamW(self.model.parameters(), lr=self.lr)
        for _ in range(self.epochs):
            loss = torch.nn.functional.binary_cross_entropy_with_logits(self.model(tokens, feature), y)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        return self

    def predict(self, inputs) -> np.ndarray:
        import torch

        tokens, feature = (torch.as_tensor(np.asarray(a), dtype=torch.float32) for a in inputs)
        with torch.no_grad():
            return (self.model(tokens, feature) > 0).numpy()
