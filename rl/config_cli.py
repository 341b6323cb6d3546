"""Command-line options from a config dataclass: one `--field` per field, its help text taken
from the docstring written under the field, so `navplan train-il --help` documents every knob."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import textwrap
from typing import Any


def field_docs(cls: type) -> dict[str, str]:
    """The string literal after each annotated field in the class body."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, following in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(following, ast.Expr) and isinstance(getattr(following, "value", None), ast.Constant):
            docs[node.target.id] = " ".join(str(following.value.value).split())
    return docs


def add_config_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        parser.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, default=None, metavar="VALUE" if default is None else type(default).__name__.upper(),
                            help=f"{docs.get(f.name, '')} (default: {default!r})")


def config_from_args(cls: type, args: argparse.Namespace, **overrides: Any):
    """Build `cls` from parsed options (`values_from_args`) and `overrides`."""
    return cls(**{**values_from_args(cls, args), **overrides})


def values_from_args(cls: type, args: argparse.Namespace) -> dict[str, Any]:
    """The fields given on the command line, parsed as JSON where they can be (numbers, null,
    true/false, lists, objects), else kept as strings; fields not given are left out (a config
    that validates its fields together is built once, from defaults, a recipe and these)."""
    values = {}
    for f in dataclasses.fields(cls):
        raw = getattr(args, f.name, None)
        if raw is None:
            continue
        try:
            value = json.loads(raw)
        except (TypeError, ValueError):
            value = raw
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            value = type(default)(**value)
        elif isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        values[f.name] = value
    return values
