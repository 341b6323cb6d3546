"""The shipped highway-env scenes in a compact file: only what varies between episodes (the map's
start, the ego history, the human future, the vehicles' keyframes) and PDM-Closed's plans, so
1,000 scenes open in milliseconds and each is rebuilt exactly (`highway.highway_scene`) when first
drawn. Format `navplan_highway_set/1`: one `.npz`, every member checksummed in a JSON header.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from navplan.core.atomic import atomic_path
from navplan.data.highway import highway_scene
from navplan.data.scene import Scene, SceneError
from navplan.scoring.scorer import SCORER_VERSION

SET_FORMAT = "navplan_highway_set/1"
PER_SCENE = ("x0", "ego_states", "human_future", "agent_counts", "pdm_closed_v1", "pdm_closed_v2")
PER_AGENT = ("vehicles", "agent_poses", "agent_velocities")


class HighwaySetError(SceneError):
    """The shipped highway set is missing, corrupt or of another format; the message names the file."""


def write_highway_set(
    entries: Iterable[tuple[Scene, dict[str, np.ndarray]]], path: str | os.PathLike, header: dict
) -> Path:
    """Write (scene, stored cache with both PDM-Closed plans) of episodes 0, 1, ... atomically;
    `header` (generator, lanes, vehicles, seed) says what made them."""
    parts: dict[str, list] = {name: [] for name in PER_SCENE + PER_AGENT}
    for episode, (scene, cache) in enumerate(entries):
        if scene.token != f"highway-{episode:06d}":
            raise ValueError(f"scene {episode} is {scene.token!r}: the set holds episodes 0, 1, ... in order")
        parts["x0"].append(min(float(lane.polygon[:, 0].min()) for lane in scene.map.lanes))
        parts["ego_states"].append(scene.ego_states)
        parts["human_future"].append(scene.human_future)
        parts["agent_counts"].append(scene.num_agents)
        for version in ("v1", "v2"):
            parts[f"pdm_closed_{version}"].append(cache[f"pdm_closed_{version}"])
        parts["vehicles"].extend(int(token.removeprefix("vehicle-")) for token in scene.agent_ids)
        parts["agent_poses"].append(scene.agent_poses)
        parts["agent_velocities"].append(scene.agent_velocities)
    arrays = {
        "x0": np.array(parts["x0"]),
        "agent_counts": np.array(parts["agent_counts"], np.int64),
        "vehicles": np.array(parts["vehicles"], np.int64),
        **{name: np.stack(parts[name]) for name in ("ego_states", "human_future", "pdm_closed_v1", "pdm_closed_v2")},
        **{name: np.concatenate(parts[name]) for name in ("agent_poses", "agent_velocities")},
    }
    meta = {
        **header,
        "format": SET_FORMAT,
        "scenes": len(arrays["x0"]),
        "scorer": SCORER_VERSION,
        "sha256": {name: _digest(array) for name, array in arrays.items()},
    }
    path = Path(path)
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, array in {"header": np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays}.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with archive.open(info, "w") as member:
                np.lib.format.write_array(member, array, allow_pickle=False)
    return path


class ShippedHighwaySet:
    """The set opened and checked once; scenes rebuilt on first use and kept."""

    def __init__(self, path: str | os.PathLike):
        self.path = path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                members = {name: data[name] for name in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
            raise HighwaySetError(f"{path}: not a readable highway set ({error})") from None
        try:
            self.header = json.loads(members.pop("header").tobytes())
        except (KeyError, ValueError) as error:
            raise HighwaySetError(f"{path}: no readable header ({error})") from None
        if self.header.get("format") != SET_FORMAT:
            raise HighwaySetError(f"{path}: format {self.header.get('format')!r}, expected {SET_FORMAT!r}")
        for name, digest in self.header.get("sha256", {}).items():
            if name not in members or _digest(members[name]) != digest:
                raise HighwaySetError(
                    f"{path}: member {name!r} missing or failing its checksum (file corrupt or edited)"
                )
        if set(members) != set(PER_SCENE + PER_AGENT):
            raise HighwaySetError(f"{path}: members {sorted(members)}, expected {sorted(PER_SCENE + PER_AGENT)}")
        self._arrays = members
        self._starts = np.concatenate([[0], np.cumsum(members["agent_counts"])])
        self._scenes: dict[int, Scene] = {}

    def __len__(self) -> int:
        return len(self._arrays["x0"])

    def scene(self, episode: int) -> Scene:
        if episode not in self._scenes:
            a, b = self._starts[episode], self._starts[episode + 1]
            arrays = self._arrays
            self._scenes[episode] = highway_scene(
                episode + self.header["seed"],
                self.header["lanes"],
                float(arrays["x0"][episode]),
                arrays["ego_states"][episode],
                arrays["human_future"][episode],
                arrays["vehicles"][a:b],
                arrays["agent_poses"][a:b],
                arrays["agent_velocities"][a:b],
            )
        return self._scenes[episode]

    def stored_cache(self, episode: int) -> dict[str, np.ndarray]:
        """PDM-Closed's plans per version, or none where the set was planned by another scorer."""
        if self.header.get("scorer") != SCORER_VERSION:
            return {}
        return {f"pdm_closed_{v}": self._arrays[f"pdm_closed_{v}"][episode] for v in ("v1", "v2")}


def _digest(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()
