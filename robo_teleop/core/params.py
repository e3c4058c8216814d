"""Settings declared once: name, default, unit, range and meaning, shared by core and node.

A core object's settings dataclass marks each field that is also a ROS
parameter with :func:`param_field`; the node declares :func:`params_of` that
class, so the default, the unit, the range and the description are written in
one place and the parameter's name is the field's. :func:`check_value` is the
one validation of a value against its :class:`Param` (choices, finiteness,
range), used on every set and on the values a node starts with.

>>> from dataclasses import dataclass
>>> @dataclass
... class Gains:
...     kp: float = param_field(100.0, 'stiffness', 'N/m', range=(0.0, 1000.0))
>>> [(p.name, p.default, p.unit) for p in params_of(Gains)]
[('kp', 100.0, 'N/m')]
>>> check_value(params_of(Gains)[0], 2000.0)
'kp must be in [0.0, 1000.0], got 2000.0'
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ['Param', 'ParamValue', 'check_value', 'param_field', 'params_of']

ParamValue = bool | int | float | str | list

_META = 'robo_teleop.param'


@dataclass(frozen=True)
class Param:
    """One parameter: name, default, meaning, unit and what values are allowed."""

    name: str
    default: ParamValue
    description: str
    unit: str = ''
    range: tuple[float, float] | None = None   # inclusive, for int and float
    choices: tuple[str, ...] | None = None      # for strings
    read_only: bool = False


def param_field(default: ParamValue | tuple, description: str, unit: str = '', *,
                range: tuple[float, float] | None = None,
                choices: Sequence[str] | None = None, read_only: bool = False):
    """A dataclass field that is also a parameter (a tuple default is a list parameter)."""
    info = {'description': description, 'unit': unit, 'range': range,
            'choices': tuple(choices) if choices is not None else None, 'read_only': read_only}
    return dataclasses.field(default=default, metadata={_META: info})


def params_of(cls, *, names: Sequence[str] | None = None) -> tuple[Param, ...]:
    """The :class:`Param` rows of the fields of dataclass ``cls`` made by :func:`param_field`
    (only ``names``, in that order, if given)."""
    fields = {f.name: f for f in dataclasses.fields(cls) if _META in f.metadata}
    chosen = fields if names is None else {n: fields[n] for n in names}
    rows = []
    for name, f in chosen.items():
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        rows.append(Param(name, default, **f.metadata[_META]))
    return tuple(rows)


def check_value(spec: Param, value) -> str | None:
    """The reason ``value`` is not acceptable for ``spec``, or None when it is."""
    if spec.choices is not None and value not in spec.choices:
        return f'{spec.name} must be one of {list(spec.choices)}, got {value!r}'
    if isinstance(value, float) and not math.isfinite(value):
        return f'{spec.name} must be finite, got {value}'
    if isinstance(value, (list, tuple)) and any(
            isinstance(v, float) and not math.isfinite(v) for v in value):
        return f'{spec.name} must be finite, got {list(value)}'
    if spec.range is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi = spec.range
        if not lo <= value <= hi:
            return f'{spec.name} must be in [{lo}, {hi}], got {value}'
    return None
