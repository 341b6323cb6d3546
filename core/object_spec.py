"""`package.module:Name` specs: a user's own class, factory or object, named by import path, so a
worker process (or a Ray worker) can build it again from a string."""

from __future__ import annotations

import importlib
import re
from typing import Any

_SPEC = re.compile(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*")


class SpecError(ValueError):
    """An argument that names nothing navplan can open (a policy, a scene source); a usage error."""


class UnknownNameError(SpecError, KeyError):
    """A name (a split, a scene token) that its source does not hold: a usage error, and a KeyError for callers
    that catch one."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0])


class ObjectSpecError(SpecError):
    """A `package.module:Name` spec that does not name an importable object; the message says which part."""


class UserCodeError(RuntimeError):
    """A user's own code (a policy, a scene source) raised: the message names the spec, the method, the
    exception's type and message; the traceback is kept as its cause (`navplan --debug` shows it)."""


def user_call(where: str, function, *args, expected: tuple[type[BaseException], ...] = (), **kwargs):
    """`function(*args, **kwargs)` with whatever it raises (SystemExit included, not Ctrl-C) as a
    `UserCodeError` naming `where`; exceptions in `expected` (a scene's own `SceneError`, say) pass."""
    try:
        return function(*args, **kwargs)
    except expected:
        raise
    except (Exception, SystemExit) as error:
        raise UserCodeError(f"{where} raised {type(error).__name__}: {error}") from error


def is_object_spec(text: str) -> bool:
    return bool(_SPEC.fullmatch(text))


def import_object(spec: str) -> Any:
    """The object `Name` (dots for attributes) of module `package.module`."""
    if not is_object_spec(spec):
        raise ObjectSpecError(f"{spec!r}: expected 'package.module:Name'")
    module_name, attribute = spec.split(":", 1)
    try:
        value: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        raise ObjectSpecError(f"{spec!r}: cannot import module {module_name!r} ({error})") from None
    except (ImportError, SyntaxError) as error:  # the module exists but does not import: say where
        raise ObjectSpecError(
            f"{spec!r}: module {module_name!r} fails to import ({type(error).__name__}: {error})"
        ) from None
    except (Exception, SystemExit) as error:  # its own code raised while importing
        raise UserCodeError(
            f"{spec!r}: module {module_name!r} fails to import ({type(error).__name__}: {error})"
        ) from error
    for part in attribute.split("."):
        try:
            value = getattr(value, part)
        except AttributeError:
            raise ObjectSpecError(f"{spec!r}: module {module_name!r} has no attribute {attribute!r}") from None
    return value
