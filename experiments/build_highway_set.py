"""Rebuild the shipped HighwayPlan-v0 scenes (`sources/highway-1000.npz`): episodes 0-999 of
highway-env (3 lanes, 20 vehicles) with PDM-Closed's plans for v1 and v2, checked scene by scene
against a fresh generation before the file is replaced.

`python -m experiments.build_highway_set [--workers N]` (about 5 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from navplan.core.atomic import atomic_path
from navplan.data.highway import GENERATOR_VERSION
from navplan.evaluation.build_store import build_store
from navplan.sources.highway import SHIPPED_SET, HighwayScenes
from navplan.sources.highway_set import ShippedHighwaySet, write_highway_set
from navplan.sources.store import load_store_entries, scenes_equal

COUNT, LANES, VEHICLES = 1000, 3, 20


def fresh_scenes() -> HighwayScenes:
    """The scenes made anew, neither from the shipped set nor the disk cache (the store's source)."""
    return HighwayScenes(COUNT, LANES, VEHICLES, fresh=True)


def build(out: Path = SHIPPED_SET, workers: int | None = None) -> Path:
    with tempfile.TemporaryDirectory() as folder:
        store = build_store("experiments.build_highway_set:fresh_scenes", Path(folder) / "highway.npz", workers=workers)
        scenes, caches = load_store_entries(store)
    header = {"generator": GENERATOR_VERSION, "lanes": LANES, "vehicles": VEHICLES, "seed": 0}
    with tempfile.TemporaryDirectory() as folder:
        candidate = write_highway_set(zip(scenes, caches, strict=True), Path(folder) / out.name, header)
        rebuilt = ShippedHighwaySet(candidate)
        if not scenes_equal([rebuilt.scene(i) for i in range(len(rebuilt))], scenes):
            raise SystemExit("the compact set does not rebuild the generated scenes exactly")
        with atomic_path(out) as tmp:
            tmp.write_bytes(candidate.read_bytes())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    args = parser.parse_args(argv)
    print(build(workers=args.workers))
    return 0


if __name__ == "__main__":
    sys.exit(main())
