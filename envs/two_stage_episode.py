"""Two-stage episodes for `NavsimPlan-v0` (`config={"version": "v2-two-stage"}`).

An episode is one group of a two-stage source: the planner first plans the first-stage frame; the
follow-up it continues on is drawn with NAVSIM's pseudo-simulation weights of where that plan ended
(`scoring.two_stage.follow_up_weights`: the nearest start almost surely, any of them once all
are far); the planner plans that follow-up, and the episode ends with reward S1 x S2, the two frames'
EPDMS (one stage each, over 14: an episode holds no frame pair for EC). Drawing follow-up i with
probability w_i makes the expected return S1 x sum_i w_i S2_i: the now side of NAVSIM's group value
without EC (NAVSIM also averages in the side of the frame 0.5 s before, which an episode does not
visit). A first stage that scores 0 ends the episode at once (the product is 0 whatever follows).
"""

from __future__ import annotations

import numpy as np

from navplan.core.object_spec import SpecError
from navplan.data.geometry import relative_to_absolute
from navplan.envs.scene_cache import SceneCache, SceneEntry
from navplan.scoring.two_stage import follow_up_weights, read_mapping

TWO_STAGE = "v2-two-stage"


class TwoStageGroups:
    """A source's groups by their first-stage frame: the follow-ups' indices, their starts read once."""

    def __init__(self, scenes: SceneCache, mapping: list):
        source = scenes.source
        self.scenes = scenes
        self.first: list[int] = []
        self._follow_ups: dict[int, list[int]] = {}
        self._starts: dict[int, np.ndarray] = {}
        for entry in mapping:
            now, _, pairs = entry
            try:
                index = source.index_of(now)
                follow = [source.index_of(pair[0]) for pair in pairs]
            except KeyError:
                continue  # a group whose frames this source does not hold (navsim keeps loaded ones only)
            if follow:
                self.first.append(index)
                self._follow_ups[index] = follow
        if not self.first:
            raise SpecError(f"{TWO_STAGE}: no group of the mapping has its frames in scenes {source.name!r}")

    def is_first(self, index: int) -> bool:
        """Whether scene `index` is a group's first-stage frame (where a two-stage episode starts)."""
        return index in self._follow_ups

    def draw(self, first: SceneEntry, plan: np.ndarray, rng: np.random.Generator) -> tuple[int, float]:
        """(the follow-up the plan leads to, its weight), drawn by NAVSIM's weights."""
        candidates = self._follow_ups[first.index]
        if first.index not in self._starts:
            self._starts[first.index] = np.array([self.scenes.get(i).cache.scene.ego[:2] for i in candidates])
        end = relative_to_absolute(first.cache.scene.ego[:3], plan[-1:])[0, :2]
        weights = follow_up_weights(end, self._starts[first.index])
        choice = int(rng.choice(len(candidates), p=weights / weights.sum()))
        return candidates[choice], float(weights[choice])


def two_stage_mapping_of(source, mapping_path: str | None) -> list:
    """The mapping an env's two-stage episodes follow: the config's file, or the source's own."""
    if mapping_path is not None:
        return read_mapping(mapping_path)
    if hasattr(source, "two_stage_mapping"):
        return source.two_stage_mapping()
    raise SpecError(
        f"config version {TWO_STAGE!r}: scenes {source.name!r} carry no two-stage mapping; give navsim's with "
        "config mapping (its train_test_split/*_two_stage.yaml) or use scenes synthetic-hard"
    )
