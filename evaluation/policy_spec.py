"""What `evaluate(policy, ...)` and `navplan benchmark --policy` accept, made into a `Policy`:

- a `Policy` object, or any callable `obs_batch -> plans [B, 8, 3]`;
- a built-in name (`constant_velocity`, `human`, `pdm_closed`);
- a saved planner folder (`DiffusionPlanner.save`);
- `package.module:Name`: a `Policy` class or a zero-argument factory (built with `kwargs`), or a
  module-level policy or callable; worker processes and Ray workers rebuild it from the string;
- a JSON composition of saved folders: `{"hybrid": [A, B], "scorer": S}` or
  `{"dual": [FAST, SLOW], "scorer": S, "gamma": g}`.
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from navplan.core.object_spec import SpecError, import_object, is_object_spec, user_call
from navplan.policies.base import CallablePolicy, Policy

PolicySpec = Policy | Callable | str | Path


def resolve_policy(spec: PolicySpec, kwargs: dict | None = None) -> Policy:
    """The `Policy` a spec names; `kwargs` go to a class, a factory or a built-in's constructor."""
    kwargs = dict(kwargs or {})
    if isinstance(spec, Policy) or (callable(spec) and not isinstance(spec, (str, Path, type))):
        _no_kwargs(kwargs, "a policy object")
        return spec if isinstance(spec, Policy) else CallablePolicy(spec)
    if isinstance(spec, type):
        return _from_object(spec, kwargs, spec.__name__)
    if not isinstance(spec, (str, Path)):
        raise SpecError(
            f"policy must be a Policy, a callable, a name, a folder or 'package.module:Name', got {type(spec).__name__}"
        )
    text = str(spec)
    from navplan.policies.rule_based import RULE_BASED

    if text in RULE_BASED:
        return _from_object(RULE_BASED[text], kwargs, text)
    if text.lstrip().startswith("{"):
        _no_kwargs(kwargs, "a composed policy")
        return _composed(text)
    folder = Path(text)
    if (folder / "config.json").exists() and (folder / "model.safetensors").exists():
        _no_kwargs(kwargs, "a saved planner")
        from navplan.policies.planner import DiffusionPlanner

        return DiffusionPlanner.load(folder)
    if is_object_spec(text) and not folder.exists():
        return _from_object(import_object(text), kwargs, text)
    raise SpecError(
        f"unknown policy {text!r}: a name of {sorted(RULE_BASED)}, a saved planner folder (config.json + "
        f"model.safetensors), "
        "'package.module:Name' or a JSON composition"
    )


def policy_label(spec: PolicySpec) -> str:
    """A short name of a spec for progress bars and tables."""
    if isinstance(spec, (str, Path)):
        return str(spec) if len(str(spec)) <= 40 else str(spec)[:37] + "..."
    return getattr(spec, "name", None) or getattr(spec, "__name__", type(spec).__name__)


def _from_object(value: Any, kwargs: dict, where: str) -> Policy:
    """A class or zero-argument factory is called (with kwargs); a policy or callable is used as it is."""
    if isinstance(value, Policy):
        _no_kwargs(kwargs, f"{where} (a policy object)")
        return value
    if isinstance(value, type) or (callable(value) and _is_factory(value)):
        try:
            inspect.signature(value).bind(**kwargs)
        except TypeError as error:  # the kwargs do not fit its signature (a TypeError inside it is the user's own)
            raise SpecError(f"policy {where!r} could not be built with kwargs {kwargs}: {error}") from None
        except ValueError:  # no signature to check (a builtin): calling it tells
            pass
        built = user_call(f"policy {where!r}: building it", value, **kwargs)
        if isinstance(built, Policy):
            return built
        if callable(built):
            return CallablePolicy(built, name=where)
        raise SpecError(
            f"policy {where!r} built a {type(built).__name__}, not a Policy or a callable obs_batch -> plans"
        )
    if callable(value):
        _no_kwargs(kwargs, f"{where} (a plan function)")
        return CallablePolicy(value, name=where)
    raise SpecError(
        f"policy {where!r} is a {type(value).__name__}: expected a Policy class or object, a factory or a callable"
    )


def _is_factory(function: Callable) -> bool:
    """A callable with no required argument builds a policy; one that takes `obs_batch` is one."""
    try:
        parameters = inspect.signature(function).parameters.values()
    except (TypeError, ValueError):
        return False
    return not any(
        p.kind is p.VAR_POSITIONAL
        or (p.default is inspect.Parameter.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD))
        for p in parameters
    )


def _no_kwargs(kwargs: dict, what: str) -> None:
    if kwargs:
        raise SpecError(f"policy kwargs {sorted(kwargs)} given for {what}, which takes none")


def _composed(text: str) -> Policy:
    from navplan.selection.dual import DualDrive
    from navplan.selection.hybrid import HybridDrive
    from navplan.selection.scorer import TrajectoryScorer

    try:
        composed = json.loads(text)
    except ValueError as error:
        raise ValueError(f"composed policy {text[:60]!r}: not valid JSON ({error})") from None
    if not isinstance(composed, dict) or "scorer" not in composed or not ({"hybrid", "dual"} & set(composed)):
        got = sorted(composed) if isinstance(composed, dict) else composed
        raise ValueError(f"a composed policy needs 'hybrid' or 'dual' and 'scorer', got {got!r}")
    scorer = TrajectoryScorer.load(composed["scorer"])
    if "hybrid" in composed:
        return HybridDrive([resolve_policy(b) for b in composed["hybrid"]], scorer)
    fast, slow = (resolve_policy(b) for b in composed["dual"])
    if "gamma" not in composed:
        raise ValueError("a composed 'dual' policy needs 'gamma'")
    return DualDrive(fast, slow, scorer, float(composed["gamma"]))
