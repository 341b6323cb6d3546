"""Configs checked where they are built: a bad count or rate is refused naming its field, before any
training starts (the command line checks the same fields when it parses them)."""

from __future__ import annotations

from typing import Any


def check_positive(
    config: Any, integers: tuple[str, ...] = (), numbers: tuple[str, ...] = (), optional: tuple[str, ...] = ()
) -> None:
    """Refuse a config whose count fields (`integers`, `optional` ones may be None) are not positive
    integers, or whose `numbers` are not positive: the error names the field, at construction."""
    kind = type(config).__name__
    for name in integers + optional:
        value = getattr(config, name)
        if value is None and name in optional:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(
                f"{kind}.{name} must be a positive integer{' or None' if name in optional else ''}, got {value!r}"
            )
    for name in numbers:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < float("inf"):
            raise ValueError(f"{kind}.{name} must be a positive finite number, got {value!r}")
