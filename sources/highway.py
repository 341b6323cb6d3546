"""Scenes made with highway-env: its straight multi-lane road and its IDM/MOBIL traffic, rolled
forward to give the logged futures, with an IDM/MOBIL-driven ego whose future is the human plan.

highway-env is the proxy the field runs CI on; turning its frames into `Scene`s lets every policy,
trainer and the exact PDM scorer run on it unchanged.

The default set (3 lanes, 20 vehicles, episodes 0-999: `highway-1000` and every `highway-N` up to
it) ships with the package as one compact file, `highway-1000.npz` (`highway_set`), with
PDM-Closed's plans for both versions, so a fresh machine's first episode costs a scene decode and a
scoring cache, not a highway-env simulation and a PDM-Closed plan. Other scenes are made when first
drawn, in the calling process (no worker pool, so a plain script without an `if __name__ ==
"__main__"` guard works), and cached as one-scene stores under `$NAVPLAN_CACHE_DIR` (default
`~/.cache/navplan`); a later process loads them in a millisecond, and a corrupt cache file is made
again. Rebuild the shipped set after a change to the generator or the scorer:
`python -m experiments.build_highway_set`.
"""

from __future__ import annotations

import os
import warnings
from functools import cache
from pathlib import Path

from navplan.data.highway import GENERATOR_VERSION, generate_highway_scene, make_highway_env
from navplan.data.scene import Scene
from navplan.data.scene_source import UnknownSceneError
from navplan.sources.store import StoreError, load_store, write_store

SHIPPED_SET = Path(__file__).with_name("highway-1000.npz")


def cache_dir() -> Path:
    return Path(os.environ.get("NAVPLAN_CACHE_DIR", Path.home() / ".cache" / "navplan"))


class HighwayScenes:
    """`count` highway-env scenes (episode seeds `seed`, `seed + 1`, ...), tokens `highway-<seed:06d>`:
    from the shipped set where it holds them, else made on first use and cached on disk. `fresh`
    makes every scene, reading neither (what a rebuild of the shipped set is checked against)."""

    def __init__(
        self,
        count: int,
        lanes: int = 3,
        vehicles: int = 20,
        seed: int = 0,
        limit: int | None = None,
        fresh: bool = False,
    ):
        if count < 1:
            raise ValueError(f"highway-N needs N >= 1 scenes, got {count}")
        self.name = f"highway-{count}"
        self.lanes, self.vehicles, self.seed = lanes, vehicles, seed
        self._size = count if limit is None else min(count, limit)
        self._env = None
        self.fresh = fresh
        self.folder = cache_dir() / f"highway-g{GENERATOR_VERSION}-l{lanes}-v{vehicles}"

    def __len__(self) -> int:
        return self._size

    def token(self, index: int) -> str:
        return f"highway-{self.seed + self._check(index):06d}"

    def index_of(self, token: str) -> int:
        if (
            isinstance(token, str)
            and token.startswith("highway-")
            and token[8:].isdigit()
            and 0 <= int(token[8:]) - self.seed < self._size
        ):
            return int(token[8:]) - self.seed
        raise UnknownSceneError(
            f"unknown scene token {token!r} for source {self.name!r} ({self._size} scenes, tokens {self.token(0)} ...)"
        )

    def scene(self, index: int) -> Scene:
        episode = self.seed + self._check(index)
        if self.fresh:
            return generate_highway_scene(episode, self.lanes, self.vehicles, self._highway_env())
        shipped = shipped_scenes(self.lanes, self.vehicles)
        if shipped is not None and episode < len(shipped):
            return shipped.scene(episode)
        path = self.folder / f"{episode:06d}.npz"
        if path.exists():
            try:
                return load_store(path)[0]
            except StoreError as error:  # a corrupt cache file is made again, not trusted
                warnings.warn(f"remaking highway scene {episode}: {error}", stacklevel=2)
        scene = generate_highway_scene(episode, self.lanes, self.vehicles, self._highway_env())
        write_store([scene], path, metadata={"generator": GENERATOR_VERSION, "episode": episode})
        return scene

    def _highway_env(self):
        if self._env is None:
            self._env = make_highway_env(self.lanes, self.vehicles)
        return self._env

    def stored_cache(self, index: int) -> dict:
        """PDM-Closed's plans of a shipped scene (none for a scene made here: planned on first use)."""
        episode = self.seed + self._check(index)
        if self.fresh:
            return {}
        shipped = shipped_scenes(self.lanes, self.vehicles)
        return shipped.stored_cache(episode) if shipped is not None and episode < len(shipped) else {}

    def fingerprint(self) -> dict:
        return {
            "kind": "highway",
            "generator": GENERATOR_VERSION,
            "scenes": self._size,
            "lanes": self.lanes,
            "vehicles": self.vehicles,
            "seed": self.seed,
        }

    def _check(self, index: int) -> int:
        if not 0 <= index < self._size:
            raise IndexError(f"scene index {index} out of range for {self.name!r} ({self._size} scenes)")
        return int(index)


@cache
def shipped_scenes(lanes: int, vehicles: int):
    """The shipped default set where it was made with these settings (episode i is scene i), else
    None; a missing or corrupt file means scenes are made as for any other settings."""
    from navplan.sources.highway_set import HighwaySetError, ShippedHighwaySet

    if not SHIPPED_SET.exists():
        return None
    try:
        shipped = ShippedHighwaySet(SHIPPED_SET)
    except HighwaySetError as error:
        warnings.warn(f"ignoring the shipped highway scenes: {error}", stacklevel=2)
        return None
    settings = {"generator": GENERATOR_VERSION, "lanes": lanes, "vehicles": vehicles, "seed": 0}
    return shipped if all(shipped.header.get(key) == value for key, value in settings.items()) else None
