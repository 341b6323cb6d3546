"""A user's own per-scene features, joined to the observation by scene token.

`gym.make("NavsimPlan-v0", config={"features": "mypackage.features:CameraTokens"})` names an object
(a class is built with no arguments, a zero-argument factory is called) that maps a scene token to a
dict of arrays and declares their spaces:

    class CameraTokens:
        observation_space = gymnasium.spaces.Dict({"camera": Box(-10, 10, (6, 256), np.float32)})

        def __call__(self, token: str) -> dict[str, np.ndarray]:
            return {"camera": self.table[token]}

so a NAVSIM agent's own sensor features (read from its feature cache by the same token) drive RL on
a metric cache's reward. Each scene's features are checked against the declared spaces once, when
the scene is first drawn, and a mismatch names the key and the token.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from navplan.core.object_spec import SpecError, import_object


class SceneFeatures:
    """The loaded provider with its declared spaces."""

    def __init__(self, provider: Callable[[str], Mapping[str, np.ndarray]], space: spaces.Dict, spec: str):
        self.provider, self.space, self.spec = provider, space, spec

    def __call__(self, token: str) -> dict[str, np.ndarray]:
        try:
            values = self.provider(token)
        except Exception as error:
            raise ValueError(
                f"features {self.spec!r} failed for scene {token!r}: {type(error).__name__}: {error}"
            ) from None
        if not isinstance(values, Mapping) or set(values) != set(self.space.spaces):
            got = sorted(values) if isinstance(values, Mapping) else type(values).__name__
            raise ValueError(
                f"features {self.spec!r} for scene {token!r}: expected keys {sorted(self.space.spaces)}, got {got}"
            )
        out = {}
        for key, box in self.space.spaces.items():
            try:
                value = np.asarray(values[key], dtype=box.dtype)
            except (TypeError, ValueError):
                raise ValueError(f"features {self.spec!r}: scene {token!r} key {key!r} is not numeric") from None
            if not box.contains(value):
                raise ValueError(
                    f"features {self.spec!r}: scene {token!r} key {key!r} of shape {value.shape} is outside its "
                    f"declared space {box}"
                )
            out[key] = value
        return out


def load_scene_features(spec: str, reserved: set[str]) -> SceneFeatures:
    """The provider `spec` names; its keys may not reuse the observation's own (`reserved`)."""
    if not isinstance(spec, str):
        raise SpecError(f"config features must be a 'package.module:Name' spec, got {type(spec).__name__}")
    value: Any = import_object(spec)
    if isinstance(value, type) or (callable(value) and not hasattr(value, "observation_space")):
        value = value()
    space = getattr(value, "observation_space", None)
    if isinstance(space, Mapping):
        space = spaces.Dict(dict(space))
    if not callable(value) or not isinstance(space, spaces.Dict):
        raise SpecError(
            f"features {spec!r}: expected a callable token -> dict of arrays with an `observation_space` "
            f"(a gymnasium Dict of Box), got {type(value).__name__}"
        )
    for key, box in space.spaces.items():
        if not isinstance(box, spaces.Box):
            raise SpecError(f"features {spec!r}: key {key!r} must be a gymnasium Box, got {type(box).__name__}")
        if key in reserved:
            raise SpecError(f"features {spec!r}: key {key!r} is one of the observation's own keys {sorted(reserved)}")
    return SceneFeatures(value, space, spec)
