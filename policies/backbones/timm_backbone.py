"""timm image models as backbones, when timm is installed (optional): features of the last stage
as tokens. Weights come only from a local file; nothing is downloaded."""

from __future__ import annotations

from navplan.envs.bev_raster import CHANNELS
from navplan.policies.backbones.base import Backbone


class TimmBackbone(Backbone):
    def __init__(
        self, model_name: str, in_channels: int = len(CHANNELS), weights_path: str | None = None, input_key: str = "bev"
    ):
        super().__init__()
        try:
            import timm
        except ImportError:
            raise ImportError(
                "TimmBackbone needs timm (pip install timm); the plain-torch backbones need nothing"
            ) from None
        self.model = timm.create_model(
            model_name, pretrained=False, in_chans=in_channels, num_classes=0, global_pool=""
        )
        self.dim, self.input_keys = self.model.num_features, (input_key,)
        if weights_path is not None:
            self.load_weights(weights_path)

    def forward(self, obs):
        x = self.model.forward_features(self._require(obs, self.input_keys[0]))
        return x.flatten(2).transpose(1, 2) if x.dim() == 4 else x
