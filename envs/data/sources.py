"""Scene sources: an indexable, token-addressable collection of scenes that the envs draw from.

A source only knows how to produce scene `i` and its token; caching of scenes, scoring caches and
observations is the env's job (`envs.scene_cache`), so a source of 1,200 generated scenes costs
nothing until a scene is drawn.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, Sequence, Union, runtime_checkable

from navplan.envs.data.synthetic import SPLITS, generate_scene, split_size
from navplan.envs.scene import Scene


class UnknownSceneError(KeyError):
    """A scene token that the source does not hold."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0])


@runtime_checkable
class SceneSource(Protocol):
    name: str

    def __len__(self) -> int: ...

    def token(self, index: int) -> str: ...

    def scene(self, index: int) -> Scene: ...

    def index_of(self, token: str) -> int: ...


class SyntheticScenes:
    """One split of the procedural generator; tokens are `<split>-<index:05d>`."""

    def __init__(self, split: str, limit: int | None = None):
        self.name = split
        self._size = split_size(split) if limit is None else min(limit, split_size(split))

    def __len__(self) -> int:
        return self._size

    def token(self, index: int) -> str:
        return f"{self.name}-{self._check(index):05d}"

    def scene(self, index: int) -> Scene:
        return generate_scene(self.name, self._check(index))

    def index_of(self, token: str) -> int:
        prefix = f"{self.name}-"
        if isinstance(token, str) and token.startswith(prefix) and token[len(prefix):].isdigit():
            index = int(token[len(prefix):])
            if index < self._size:
                return index
        raise UnknownSceneError(f"unknown scene token {token!r} for source {self.name!r} ({self._size} scenes, tokens {self.name}-00000 ...)")

    def _check(self, index: int) -> int:
        if not 0 <= index < self._size:
            raise IndexError(f"scene index {index} out of range for {self.name!r} ({self._size} scenes)")
        return int(index)


class SceneList:
    """Scenes already in memory (a reader's output, a store, hand-built tests)."""

    def __init__(self, scenes: Sequence[Scene], name: str = "scenes", caches: Sequence[dict] | None = None):
        if len(scenes) == 0:
            raise ValueError(f"scene source {name!r} is empty")
        self.name = name
        self._scenes = tuple(scenes)
        self._caches = tuple(caches) if caches is not None else tuple({} for _ in scenes)
        self._index = {scene.token: i for i, scene in enumerate(self._scenes)}
        if len(self._index) != len(self._scenes):
            raise ValueError(f"scene source {name!r} holds duplicate scene tokens")

    def __len__(self) -> int:
        return len(self._scenes)

    def token(self, index: int) -> str:
        return self._scenes[index].token

    def scene(self, index: int) -> Scene:
        return self._scenes[index]

    def stored_cache(self, index: int) -> dict:
        """The scene's stored scoring cache (PDM-Closed poses per version), if any."""
        return self._caches[index]

    def index_of(self, token: str) -> int:
        try:
            return self._index[token]
        except (KeyError, TypeError):
            raise UnknownSceneError(f"unknown scene token {token!r} for source {self.name!r} ({len(self)} scenes)") from None


def open_source(spec: Union[str, Path, SceneSource], limit: int | None = None) -> SceneSource:
    """A split name (`synthetic-train`, ...), `highway-N` (N highway-env scenes, cached), a folder
    of Argoverse 2 logs, OpenScene log pickles (maps from `NUPLAN_MAPS_ROOT`), a
    `navsim_ref_scene/1` JSON file or folder, a scene store (`.npz`), or a source object."""
    if isinstance(spec, SceneSource) and not isinstance(spec, (str, Path)):
        return spec
    text = str(spec)
    if text in SPLITS:
        return SyntheticScenes(text, limit)
    if text.startswith("highway-") and text[len("highway-"):].isdigit():
        from navplan.envs.data.highway import highway_scenes

        return _limited(SceneList(highway_scenes(int(text[len("highway-"):])), text), limit)
    path = Path(text)
    if path.suffix == ".npz":
        from navplan.envs.data.store import load_store_entries

        scenes, caches = load_store_entries(path)
        return _limited(SceneList(scenes, path.stem, caches), limit)
    if path.is_dir() and (next(path.rglob("city_SE3_egovehicle.feather"), None) or next(path.rglob("scenario_*.parquet"), None)):
        from navplan.envs.data.av2 import load_av2_logs

        return _limited(SceneList(load_av2_logs(path), path.name), limit)
    if path.suffix == ".pkl" or (path.is_dir() and next(path.rglob("*.pkl"), None)):
        from navplan.envs.data.navsim import load_navsim_scenes

        return _limited(SceneList(load_navsim_scenes(path), path.name), limit)
    if path.is_dir() or path.suffix == ".json":
        from navplan.envs.data.json_scene import load_json_scene

        files = sorted(f for f in path.glob("*.json") if not f.name.endswith(".official.json")) if path.is_dir() else [path]
        if not files:
            raise FileNotFoundError(f"no scene JSON files in {path}")
        return _limited(SceneList([load_json_scene(f).scene for f in files], path.stem), limit)
    raise ValueError(f"unknown scene source {text!r}: expected one of {sorted(SPLITS)}, highway-N, a .json file or folder, or a .npz store")


def _limited(source: SceneList, limit: int | None) -> SceneSource:
    if limit is None or limit >= len(source):
        return source
    return SceneList([source.scene(i) for i in range(limit)], source.name, [source.stored_cache(i) for i in range(limit)])
