"""`navplan build-store`: any scene source into one checksummed `.npz` scene store."""

from __future__ import annotations

from tqdm import tqdm

from envs.data.sources import open_source
from envs.data.store import write_store


def run_build_store(scenes: str, out: str, limit: int | None = None) -> int:
    source = open_source(scenes, limit)
    items = [source.scene(i) for i in tqdm(range(len(source)), desc=f"scenes of {source.name}")]
    path = write_store(items, out, metadata={"source": source.name, "count": len(items)})
    print(f"wrote {len(items)} scenes to {path}")
    return 0
