"""Parameter-dataclass filling and validation shared by the fault and sim packages (pure Python).

(The controller package keeps its own copy of these few lines on purpose: it must run against a real rig
with neither the simulator nor the fault injector installed.)
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping


class ParamError(ValueError):
    """A parameter is invalid; the message names it, the bad value and what is accepted."""


def fill_dataclass(cls, mapping: Mapping[str, Any], what: str):
    """Build ``cls`` from ``mapping``: unknown keys rejected, values coerced to the defaults' types.

    Tuple-valued fields must get a sequence of the default's length of finite numbers; float fields a
    finite number; int, bool and str fields their own type.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ParamError(f'{what}: unknown parameter(s) {unknown}; accepted: {sorted(fields)}')
    values = {}
    for name, value in mapping.items():
        default = fields[name].default
        values[name] = _coerce(what, name, value, default)
    return cls(**values)


def _coerce(what: str, name: str, value: Any, default: Any) -> Any:
    if isinstance(default, tuple):
        if isinstance(value, (str, bytes)) or not hasattr(value, '__len__') or len(value) != len(default):
            raise ParamError(f'{what}: {name}={value!r} must be a list of {len(default)} numbers')
        return tuple(_coerce(what, f'{name}[{i}]', v, 0.0) for i, v in enumerate(value))
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParamError(f'{what}: {name}={value!r} must be true or false')
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f'{what}: {name}={value!r} must be an integer')
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParamError(f'{what}: {name}={value!r} must be a finite number')
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParamError(f'{what}: {name}={value!r} must be a string')
        return value
    return value


def require(condition: bool, what: str, name: str, value: Any, accepted: str) -> None:
    """Raise ParamError('<what>: <name>=<value> ...; accepted: <accepted>') unless condition."""
    if not condition:
        raise ParamError(f'{what}: {name}={value!r} is invalid; accepted: {accepted}')
