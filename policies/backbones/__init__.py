"""Backbones by name: observation -> tokens [B, L, d]."""

from __future__ import annotations

from navplan.policies.backbones.base import Backbone
from navplan.policies.backbones.cached import CachedFeatureBackbone
from navplan.policies.backbones.image import ResNetBackbone, ViTBackbone
from navplan.policies.backbones.vector import SceneVectorBackbone

BACKBONES = {
    "resnet": ResNetBackbone,
    "vit": ViTBackbone,
    "vector_small": lambda **kw: SceneVectorBackbone("small", **kw),
    "vector_large": lambda **kw: SceneVectorBackbone("large", **kw),
    "cached": CachedFeatureBackbone,
}
BACKBONE_NAMES = (*sorted(BACKBONES), "timm")  # every name make_backbone builds (timm imported only when asked)


def make_backbone(name: str, **kwargs) -> Backbone:
    if name == "timm":
        from navplan.policies.backbones.timm_backbone import TimmBackbone

        return TimmBackbone(**kwargs)
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}; known: {list(BACKBONE_NAMES)}")
    return BACKBONES[name](**kwargs)


__all__ = ["BACKBONES", "BACKBONE_NAMES", "Backbone", "make_backbone"]
