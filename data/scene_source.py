"""Scene sources: an indexable, token-addressable collection of scenes that the envs draw from.

A source only knows how to produce scene `i` and its token; caching of scenes, scoring caches and
observations is the env's job (`navplan.envs.scene_cache`), so a source of 1,200 generated scenes costs
nothing until a scene is drawn. Which reader a spec goes to is `navplan.sources.catalog`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from navplan.core.fingerprint import class_code_digest, digest, file_digest, qualified_name
from navplan.core.object_spec import SpecError, UnknownNameError, user_call
from navplan.data.scene import Scene, SceneError, scene_digest
from navplan.data.synthetic import SPLIT_VERSION, generate_scene, split_size


class SceneSourceNotFound(SpecError, FileNotFoundError):
    """A scene source that names no file, folder or known split (a ValueError and a FileNotFoundError)."""


class UnknownSceneError(UnknownNameError):
    """A scene token that the source does not hold."""


@runtime_checkable
class SceneSource(Protocol):
    name: str

    def __len__(self) -> int: ...

    def token(self, index: int) -> str: ...

    def scene(self, index: int) -> Scene: ...

    def index_of(self, token: str) -> int: ...


def indexed(index: dict[str, int], token: str, name: str) -> int:
    """`index[token]` of a source's token -> index map, or `UnknownSceneError` naming the source."""
    try:
        return index[token]
    except (KeyError, TypeError):
        raise UnknownSceneError(f"unknown scene token {token!r} for source {name!r} ({len(index)} scenes)") from None


def source_fingerprint(source: SceneSource) -> dict:
    """What a source holds, for the fingerprint of an output made from it: the source's own
    `fingerprint()` if it has one, else its class, name, size and the digest of its tokens."""
    if callable(getattr(source, "fingerprint", None)):
        return source.fingerprint()
    return _default_fingerprint(source, type(source))


def _default_fingerprint(source: SceneSource, kind: type) -> dict:
    # its code too (an edited reader is another source), not its state: a cache it fills differs by run
    return {
        "kind": qualified_name(kind),
        "code_sha256": class_code_digest(kind),
        "name": getattr(source, "name", None),
        "scenes": len(source),
        "tokens_sha256": digest([source.token(i) for i in range(len(source))]),
    }


class SyntheticScenes:
    """One split of the procedural generator; tokens are `<split>-<index:05d>`."""

    def __init__(self, split: str, limit: int | None = None):
        self.name = split
        self._size = split_size(split) if limit is None else min(limit, split_size(split))

    def __len__(self) -> int:
        return self._size

    def fingerprint(self) -> dict:
        return {"kind": "synthetic", "split": self.name, "split_version": SPLIT_VERSION, "scenes": self._size}

    def token(self, index: int) -> str:
        return f"{self.name}-{self._check(index):05d}"

    def scene(self, index: int) -> Scene:
        return generate_scene(self.name, self._check(index))

    def index_of(self, token: str) -> int:
        prefix = f"{self.name}-"
        if isinstance(token, str) and token.startswith(prefix) and token[len(prefix) :].isdigit():
            index = int(token[len(prefix) :])
            if index < self._size:
                return index
        raise UnknownSceneError(
            f"unknown scene token {token!r} for source {self.name!r} ({self._size} scenes, tokens "
            f"{self.name}-00000 ...)"
        )

    def _check(self, index: int) -> int:
        if not 0 <= index < self._size:
            raise IndexError(f"scene index {index} out of range for {self.name!r} ({self._size} scenes)")
        return int(index)


class SceneList:
    """Scenes already in memory (a reader's output, a store, hand-built tests)."""

    def __init__(
        self,
        scenes: Sequence[Scene],
        name: str = "scenes",
        caches: Sequence[dict] | None = None,
        content_sha256: str | None = None,
    ):
        if len(scenes) == 0:
            raise ValueError(f"scene source {name!r} is empty")
        self.name = name
        self._scenes = tuple(scenes)
        self._caches = tuple(caches) if caches is not None else tuple({} for _ in scenes)
        self._index = {scene.token: i for i, scene in enumerate(self._scenes)}
        if len(self._index) != len(self._scenes):
            raise ValueError(f"scene source {name!r} holds duplicate scene tokens")
        self._content = content_sha256

    def __len__(self) -> int:
        return len(self._scenes)

    def fingerprint(self) -> dict:
        """The scenes' content (a store passes its checksummed manifest's digest; else every scene is hashed once)."""
        if self._content is None:
            self._content = digest([scene_digest(scene) for scene in self._scenes])
        return {"kind": "scenes", "name": self.name, "scenes": len(self), "content_sha256": self._content}

    def token(self, index: int) -> str:
        return self._scenes[index].token

    def scene(self, index: int) -> Scene:
        return self._scenes[index]

    def stored_cache(self, index: int) -> dict:
        """The scene's stored scoring cache (PDM-Closed poses per version), if any."""
        return self._caches[index]

    def index_of(self, token: str) -> int:
        return indexed(self._index, token, self.name)


class JsonSceneFiles:
    """The `navsim_ref_scene/1` files of a folder, each read when its scene is drawn: a bad file
    fails its own scene, by name, and the others are still read. Tokens are the file stems (the
    format's `name`)."""

    def __init__(self, files: Sequence[Path], name: str):
        self.files, self.name = list(files), name
        self._index = {f.stem: i for i, f in enumerate(self.files)}

    def __len__(self) -> int:
        return len(self.files)

    def token(self, index: int) -> str:
        return self.files[index].stem

    def scene(self, index: int) -> Scene:
        from navplan.data.json_scene import JsonSceneError, load_json_scene

        path = self.files[index]
        scene = load_json_scene(path).scene
        if scene.token != path.stem:
            raise JsonSceneError(f"{path}: key 'name': must equal the file stem {path.stem!r}, got {scene.token!r}")
        return scene

    def index_of(self, token: str) -> int:
        return indexed(self._index, token, self.name)

    def fingerprint(self) -> dict:
        return {
            "kind": "json",
            "name": self.name,
            "scenes": len(self),
            "content_sha256": digest([(f.name, file_digest(f)) for f in self.files]),
        }


class GuardedSource:
    """A user's `SceneSource` whose methods, when they fail, fail as one line naming the spec and the
    method (`UserCodeError`); a scene the source itself refuses (`SceneError`) is left out as any is."""

    def __init__(self, source: SceneSource, spec: str):
        self.source, self.spec = source, spec
        self.name = str(user_call(f"scenes {spec!r}: .name", getattr, source, "name"))

    def __len__(self) -> int:
        return user_call(f"scenes {self.spec!r}: __len__()", len, self.source)

    def token(self, index: int) -> str:
        return user_call(f"scenes {self.spec!r}: token({index})", self.source.token, index)

    def scene(self, index: int) -> Scene:
        """The user's scene, through `Scene.validate` as every reader's: a bad one is left out by name."""
        scene = user_call(f"scenes {self.spec!r}: scene({index})", self.source.scene, index, expected=(SceneError,))
        if not isinstance(scene, Scene):
            raise SceneError(f"scenes {self.spec!r}: scene({index}) returned a {type(scene).__name__}, not a Scene")
        return scene.validate()

    def index_of(self, token: str) -> int:
        return user_call(
            f"scenes {self.spec!r}: index_of({token!r})", self.source.index_of, token, expected=(KeyError,)
        )

    def fingerprint(self) -> dict:
        if callable(getattr(self.source, "fingerprint", None)):
            return user_call(f"scenes {self.spec!r}: fingerprint()", self.source.fingerprint)
        return _default_fingerprint(self, type(self.source))  # its tokens read through the guard

    def __getattr__(self, name: str):  # what else the source offers (a two-stage mapping, say), as it is
        if name in ("source", "spec"):
            raise AttributeError(name)
        return getattr(self.source, name)


def limited(source: SceneSource, limit: int | None) -> SceneSource:
    if len(source) == 0:  # a run over no scenes would report nothing and exit 0
        raise SpecError(f"scenes {getattr(source, 'name', type(source).__name__)!r}: the source holds no scenes")
    if limit is None or limit >= len(source):
        return source
    if hasattr(source, "first"):  # a source that limits itself (metric caches: its first files alone)
        return source.first(limit)
    if isinstance(source, SceneList):
        return SceneList(
            [source.scene(i) for i in range(limit)], source.name, [source.stored_cache(i) for i in range(limit)]
        )
    return LimitedSource(source, limit)


class ConcatSource:
    """Several sources as one (`synthetic-train+synthetic-rl`): their scenes in order; tokens must
    not repeat across them."""

    def __init__(self, sources: Sequence[SceneSource], name: str):
        self.sources, self.name = tuple(sources), name
        self._starts = np.cumsum([0] + [len(s) for s in self.sources])
        tokens = [s.token(i) for s in self.sources for i in range(len(s))]
        if len(set(tokens)) != len(tokens):
            raise SpecError(f"scenes {name!r}: the sources share scene tokens")

    def __len__(self) -> int:
        return int(self._starts[-1])

    def _part(self, index: int) -> tuple[SceneSource, int]:
        if not 0 <= index < len(self):
            raise IndexError(f"{self.name} has {len(self)} scenes; index {index} is out of range")
        part = int(np.searchsorted(self._starts, index, side="right") - 1)
        return self.sources[part], index - int(self._starts[part])

    def fingerprint(self) -> dict:
        return {"kind": "concat", "name": self.name, "parts": [source_fingerprint(s) for s in self.sources]}

    def token(self, index: int) -> str:
        source, i = self._part(index)
        return source.token(i)

    def scene(self, index: int) -> Scene:
        source, i = self._part(index)
        return source.scene(i)

    def stored_cache(self, index: int) -> dict:
        source, i = self._part(index)
        return source.stored_cache(i) if hasattr(source, "stored_cache") else {}

    def index_of(self, token: str) -> int:
        for start, source in zip(self._starts, self.sources, strict=False):
            try:
                return int(start) + source.index_of(token)
            except (KeyError, UnknownSceneError):
                continue
        raise UnknownSceneError(f"scene {token!r} is not in {self.name}")


class LimitedSource:
    """The first `limit` scenes of another source (built lazily, as the source builds them)."""

    def __init__(self, source: SceneSource, limit: int):
        self.source, self._size = source, limit
        self.name = getattr(source, "name", type(source).__name__)

    def __len__(self) -> int:
        return self._size

    def token(self, index: int) -> str:
        return self.source.token(self._check(index))

    def scene(self, index: int) -> Scene:
        return self.source.scene(self._check(index))

    def index_of(self, token: str) -> int:
        index = self.source.index_of(token)
        if index >= self._size:
            raise UnknownSceneError(f"scene token {token!r} lies past the first {self._size} scenes of {self.name!r}")
        return index

    def fingerprint(self) -> dict:
        return {"limited_to": self._size, "of": source_fingerprint(self.source)}

    def _check(self, index: int) -> int:
        if not 0 <= index < self._size:
            raise IndexError(f"scene index {index} out of range for {self.name!r} ({self._size} scenes)")
        return int(index)
