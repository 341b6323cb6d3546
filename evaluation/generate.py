"""`navplan generate`: a synthetic split written as navsim_ref_scene/1 JSON files, one per scene,
for tools that read scenes from files rather than from navplan."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from navplan.data.json_scene import JsonScene, write_json_scene
from navplan.data.synthetic import generate_scene, split_size
from navplan.evaluation.cli.commands import Command, positive_int


def write_split(split: str, out: str, limit: int | None = None) -> int:
    """Write the first `limit` scenes (all by default) of `split` into the folder `out`."""
    n = split_size(split) if limit is None else min(limit, split_size(split))
    for i in tqdm(range(n), desc=f"writing {split}", unit="scene"):
        scene = generate_scene(split, i)
        write_json_scene(JsonScene(scene, ()), Path(out) / f"{scene.token}.json")
    return 0


def _arguments(parser) -> None:
    parser.add_argument(
        "--scenes",
        required=True,
        metavar="SPLIT",
        help="synthetic-train | synthetic-val | synthetic-test | synthetic-rl | synthetic-mini",
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--limit", type=positive_int, default=None, help="write only the first N scenes")


COMMAND = Command(
    "write a synthetic split as navsim_ref_scene/1 JSON files",
    _arguments,
    lambda args: write_split(args.scenes, args.out, args.limit),
)
