"""Image backbones in plain torch for the BEV raster (or camera images, any [B, C, H, W] key):
a ResNet-style CNN and a small ViT. Their token grids are what the DiT cross-attends to."""

from __future__ import annotations

import torch
from torch import nn

from navplan.envs.bev_raster import CHANNELS
from navplan.policies.backbones.base import Backbone


class BasicBlock(nn.Module):
    """ResNet's basic block (two 3x3 convs, batch norm, identity or 1x1 shortcut)."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False),
            nn.BatchNorm2d(c_out),
        )
        self.shortcut = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))
        )

    def forward(self, x):
        return torch.relu(self.body(x) + self.shortcut(x))


class ResNetBackbone(Backbone):
    """Stem + stages of basic blocks, each halving the resolution; tokens = the last feature map."""

    def __init__(
        self,
        in_channels: int = len(CHANNELS),
        widths: tuple[int, ...] = (32, 64, 128),
        blocks: int = 1,
        input_key: str = "bev",
    ):
        super().__init__()
        self.dim, self.input_keys = widths[-1], (input_key,)
        layers: list[nn.Module] = [
            nn.Conv2d(in_channels, widths[0], 3, 2, 1, bias=False),
            nn.BatchNorm2d(widths[0]),
            nn.ReLU(inplace=True),
        ]
        c = widths[0]
        for i, w in enumerate(widths):
            for j in range(blocks):
                layers.append(BasicBlock(c, w, 2 if (j == 0 and i > 0) else 1))
                c = w
        self.net = nn.Sequential(*layers)

    def forward(self, obs):
        x = self.net(self._require(obs, self.input_keys[0]))
        return x.flatten(2).transpose(1, 2)  # [B, h * w, C]


class ViTBackbone(Backbone):
    """Patch embedding + a pre-norm transformer encoder; tokens = the patches."""

    def __init__(
        self,
        in_channels: int = len(CHANNELS),
        image_size: int = 64,
        patch: int = 8,
        dim: int = 128,
        depth: int = 4,
        heads: int = 4,
        input_key: str = "bev",
    ):
        super().__init__()
        if image_size % patch:
            raise ValueError(f"image_size {image_size} is not a multiple of patch {patch}")
        self.dim, self.input_keys = dim, (input_key,)
        self.embed = nn.Conv2d(in_channels, dim, patch, patch)
        self.position = nn.Parameter(torch.randn((image_size // patch) ** 2, dim) * 0.02)
        layer = nn.TransformerEncoderLayer(
            dim, heads, 4 * dim, dropout=0.0, batch_first=True, norm_first=True, activation="gelu"
        )
        self.encoder = nn.TransformerEncoder(layer, depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(dim)

    def forward(self, obs):
        x = self.embed(self._require(obs, self.input_keys[0])).flatten(2).transpose(1, 2) + self.position[None]
        return self.norm(self.encoder(x))
