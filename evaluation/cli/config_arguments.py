"""Command-line options from a config dataclass: one `--field` per field, its help text taken
from the docstring written under the field, so `navplan train-il --help` documents every knob."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import textwrap
import types
import typing
from collections.abc import Callable
from typing import Any


def field_docs(cls: type) -> dict[str, str]:
    """The string literal after each annotated field in the class body."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, following in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(following, ast.Expr)
            and isinstance(getattr(following, "value", None), ast.Constant)
        ):
            docs[node.target.id] = " ".join(str(following.value.value).split())
    return docs


def add_config_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One `--field` per dataclass field, parsed and checked by the field's type (a bad value is a
    usage error naming the option, before anything runs)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        parser.add_argument(
            f"--{f.name.replace('_', '-')}",
            dest=f.name,
            default=None,
            type=value_parser(hints[f.name]),
            metavar="VALUE" if default is None else type(default).__name__.upper(),
            help=f"{docs.get(f.name, '')} (default: {default!r})",
        )


def value_parser(kind: Any) -> Callable[[str], Any]:
    """A parser of one option's text for a field of type `kind`: numbers, true/false, null for an
    Optional, JSON lists for tuples, JSON objects for dicts and nested dataclasses."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is typing.Union or (types.UnionType is not None and origin is types.UnionType):
        inner = [a for a in args if a is not type(None)]
        parse_inner = value_parser(inner[0]) if len(inner) == 1 else str
        return lambda text: None if text.strip().lower() in ("null", "none") else parse_inner(text)
    if kind is bool:
        return _boolean
    if kind is int:
        return _integer
    if kind is float:
        return _number
    if kind is str:
        return str
    if kind is tuple or origin is tuple:
        return lambda text: tuple(parse_json(text, list, "a JSON list, e.g. [0.9, 0.95]"))
    if kind is dict or origin is dict:
        return lambda text: parse_json(text, dict, 'a JSON object, e.g. {"bev": true}')
    if dataclasses.is_dataclass(kind):
        return lambda text: _dataclass(kind, parse_json(text, dict, f"a JSON object of {kind.__name__} fields"))
    return str


def _boolean(text: str) -> bool:
    value = text.strip().lower()
    if value in ("true", "1", "yes"):
        return True
    if value in ("false", "0", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def parse_json(text: str, kind: type, what: str):
    """An option's JSON value of type `kind`, or a usage error saying what was expected."""
    try:
        value = json.loads(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r} ({error})") from None
    if not isinstance(value, kind):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def _dataclass(kind: type, value: dict):
    known = {f.name for f in dataclasses.fields(kind)}
    unknown = sorted(set(value) - known)
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown {kind.__name__} field(s) {unknown}; known: {sorted(known)}")
    try:
        return kind(**value)
    except (TypeError, ValueError) as error:
        raise argparse.ArgumentTypeError(f"{kind.__name__}: {error}") from None


def config_from_args(cls: type, args: argparse.Namespace, **overrides: Any):
    """Build `cls` from parsed options (`values_from_args`) and `overrides`."""
    return cls(**{**values_from_args(cls, args), **overrides})


def values_from_args(cls: type, args: argparse.Namespace) -> dict[str, Any]:
    """The fields given on the command line (already parsed by their types); fields not given are
    left out (a config that validates its fields together is built once, from defaults, a recipe
    and these)."""
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None}
