"""Cached features: hidden states of a VLM (InternVL, Qwen-VL) or any encoder, precomputed per scene
token and served by the env as the `features` observation (`observation={"features_path": F}`,
an .npz or .safetensors file, see `core.feature_cache`). This package never runs the VLM."""

from __future__ import annotations

from torch import nn

from navplan.policies.backbones.base import Backbone


class CachedFeatureBackbone(Backbone):
    input_keys = ("features",)

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self.identity = nn.Identity()

    def forward(self, obs):
        features = self._require(obs, "features")
        if features.shape[-1] != self.dim:
            raise ValueError(f"cached features have width {features.shape[-1]}, the backbone was built for {self.dim}")
        return self.identity(features)
