"""Edit a NAVSIM metric cache in a test: read its record tree (`nuplan_pickle`), change fields, and
pickle it back under the same NAVSIM / nuPlan class names (stand-in modules exist only while writing),
lzma-compressed as NAVSIM writes it. Nothing of navsim or nuPlan is imported or needed."""

from __future__ import annotations

import contextlib
import copy
import lzma
import pickle
import sys
import types
from pathlib import Path

from navplan.data.nuplan_pickle import Record, load_lzma_pickle


def read_tree(path: Path) -> Record:
    return load_lzma_pickle(Path(path).read_bytes())


@contextlib.contextmanager
def _stand_ins(classes: set[str]):
    """Importable classes named as NAVSIM's, so pickle writes their real module and name."""
    added, made = [], {}
    for qualified in classes:
        module, name = qualified.rsplit(".", 1)
        parts = module.split(".")
        for i in range(1, len(parts) + 1):
            prefix = ".".join(parts[:i])
            if prefix not in sys.modules:
                sys.modules[prefix] = types.ModuleType(prefix)
                added.append(prefix)
        made[qualified] = type(name, (), {"__module__": module, "__qualname__": name})
        setattr(sys.modules[module], name, made[qualified])
    try:
        yield made
    finally:
        for prefix in added:
            del sys.modules[prefix]


def _classes(value, out: set[str]) -> set[str]:
    if isinstance(value, Record):
        out.add(value.cls)
        for item in (*value.args, *(value.fields[key] for key in value.field_names())):
            _classes(item, out)
    elif isinstance(value, dict):
        for item in value.values():
            _classes(item, out)
    elif isinstance(value, (list, tuple)):
        for item in value:
            _classes(item, out)
    return out


def write_tree(tree, path: Path) -> Path:
    """Pickle a record tree back into a `metric_cache.pkl` (protocol 5, lzma), as NAVSIM writes one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _stand_ins(_classes(tree, set())) as made:

        class Writer(pickle.Pickler):
            def reducer_override(self, obj):
                if isinstance(obj, Record):
                    state = {key: obj.fields[key] for key in obj.field_names()}
                    return made[obj.cls], tuple(obj.args), state or None
                return NotImplemented

        import io

        buffer = io.BytesIO()
        Writer(buffer, protocol=5).dump(tree)
    path.write_bytes(lzma.compress(buffer.getvalue(), preset=0))
    return path


def edited(source: Path, target: Path, edit) -> Path:
    """`target` holds the cache at `source` after `edit(tree)` (which changes the tree in place)."""
    tree = copy.deepcopy(read_tree(source))
    edit(tree)
    return write_tree(tree, target)
