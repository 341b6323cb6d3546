"""`Backbone`: observation -> tokens [B, L, d]; frozen or trainable by a flag; local weights only."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn


class Backbone(nn.Module):
    """Subclasses set `dim` and implement `forward(obs) -> [B, L, dim]` over a dict of tensors."""

    dim: int
    input_keys: tuple[str, ...] = ()

    def __init__(self):
        super().__init__()
        self.frozen = False

    def freeze(self, frozen: bool = True) -> Backbone:
        """A frozen backbone gets no gradients and stays in eval mode (no dropout / BN updates)."""
        self.frozen = frozen
        for parameter in self.parameters():
            parameter.requires_grad_(not frozen)
        if frozen:
            super().train(False)
        return self

    def train(self, mode: bool = True) -> Backbone:
        return super().train(mode and not self.frozen)

    def load_weights(self, path: str | Path) -> Backbone:
        """Weights from a local safetensors or torch file (nothing is downloaded)."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"backbone weights {path} do not exist")
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
        missing, unexpected = self.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(
                f"{path}: weights do not fit {type(self).__name__} (missing {missing[:3]}, unexpected {unexpected[:3]})"
            )
        return self

    def _require(self, obs: dict[str, torch.Tensor], key: str) -> torch.Tensor:
        if key not in obs:
            hint = " (make the env with config={'observation': {'bev': True}})" if key == "bev" else ""
            raise KeyError(f"{type(self).__name__} needs observation key {key!r}{hint}")
        return obs[key]
