"""Numbers from user input, strictly: `np.asarray(x, float)` would read "1.5" as 1.5, drop a complex
number's imaginary part with only a warning, and unpack object arrays; a plan must be real numbers."""

from __future__ import annotations

import numpy as np


def real_array(value, name: str) -> np.ndarray:
    """`value` as float64, if it holds only real numbers (integers or floats, not booleans, strings,
    complex numbers or objects); otherwise a ValueError naming `name` and what it held."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name}: expected numbers, got a {type(value).__name__} {str(value)[:40]!r}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as error:  # ragged nesting
        raise ValueError(f"{name}: expected an array of numbers, got {type(value).__name__} ({error})") from None
    if raw.dtype.kind not in "iuf":
        kinds = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes", "O": "objects"}
        what = kinds.get(raw.dtype.kind, f"dtype {raw.dtype}")
        raise ValueError(f"{name}: expected real numbers, got {what} (dtype {raw.dtype})")
    return np.asarray(raw, dtype=np.float64)  # no copy where it is float64 already
