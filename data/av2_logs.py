"""Every Argoverse 2 log under a folder as scenes: sensor logs (`av2.SensorLog`) and motion-forecasting
scenarios (`av2_scenario`), read by the one entry the scene catalog calls."""

from __future__ import annotations

from pathlib import Path

from navplan.data.av2 import Av2Error, SensorLog
from navplan.data.av2_scenario import load_scenario
from navplan.data.scene import Scene


def load_av2_logs(root: str | Path, frame_interval: int | None = 1) -> list[Scene]:
    """Every window of every sensor log under `root` (a log folder or a folder of them)."""
    root = Path(root)
    if not root.exists():
        raise Av2Error(f"{root}: no such folder")
    dirs = (
        [root]
        if (root / "city_SE3_egovehicle.feather").exists()
        else sorted(p.parent for p in root.rglob("city_SE3_egovehicle.feather"))
    )
    scenes = [scene for d in dirs for scene in SensorLog(d).scenes(frame_interval)]
    scenario_files = sorted(root.rglob("scenario_*.parquet"))
    for path in scenario_files:
        scenes += load_scenario(path, frame_interval)
    if not scenes:
        raise Av2Error(f"{root}: no AV2 sensor logs or motion-forecasting scenarios found")
    return scenes
