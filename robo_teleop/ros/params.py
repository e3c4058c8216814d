"""Parameters declared up front, with descriptors, ranges and choices.

A node lists its parameters as :class:`Param` rows; :func:`declare_parameters`
turns them into ``ParameterDescriptor`` s (rcl itself enforces numeric ranges on
every set, including ``--params-file``), and :func:`check_parameter` is the
on-set validation for what rcl cannot express (choices, finiteness).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

ParamValue = bool | int | float | str | list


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

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f' [{self.unit}]' if self.unit else '')
        d = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if self.range is not None:
            lo, hi = self.range
            if isinstance(self.default, bool):
                raise TypeError(f'{self.name}: a bool parameter has no range')
            if isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            else:
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
            d.additional_constraints = f'range [{lo}, {hi}]'
        return d


def declare_parameters(node: Node, params: Sequence[Param]) -> None:
    """Declare every row of ``params`` on ``node`` (overrides from --params-file apply)."""
    node.declare_parameters('', [(p.name, p.default, p.descriptor()) for p in params])


def check_parameter(spec: Param, param: Parameter) -> str | None:
    """The reason ``param`` is not acceptable for ``spec``, or None when it is."""
    value = param.value
    if spec.choices is not None and value not in spec.choices:
        return f'{spec.name} must be one of {list(spec.choices)}, got {value!r}'
    if isinstance(value, float) and not math.isfinite(value):
        return f'{spec.name} must be finite, got {value}'
    if isinstance(value, list) and any(
            isinstance(v, float) and not math.isfinite(v) for v in value):
        return f'{spec.name} must be finite, got {value}'
    if spec.range is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi = spec.range
        if not lo <= value <= hi:
            return f'{spec.name} must be in [{lo}, {hi}], got {value}'
    return None


def joint_array_reason(name: str, value, *, chain=None, kind: str | None = None) -> str | None:
    """Why ``value`` is not a per-joint array of doubles for ``chain``, or None.

    ``kind``: None (any finite doubles), 'positive', 'non_negative' or 'limits'
    (inside the chain's joint limits). Without a chain only the type is checked.
    """
    try:
        values = [float(v) for v in value] if not isinstance(value, str) else None
    except (TypeError, ValueError):
        values = None
    if values is None:
        return f'{name} must be an array of doubles, got {value!r}'
    if chain is None:
        return None
    if len(values) != chain.n:
        return f'{name} must have {chain.n} values (one per joint), got {len(values)}'
    if kind == 'positive' and any(v <= 0 for v in values):
        return f'{name} must be > 0 for every joint, got {values}'
    if kind == 'non_negative' and any(v < 0 for v in values):
        return f'{name} must be >= 0 for every joint, got {values}'
    if kind == 'limits':
        outside = [chain.joint_names[i] for i, v in enumerate(values)
                   if not chain.lower[i] <= v <= chain.upper[i]]
        if outside:
            return f'{name} is outside the joint limits at {outside}'
    return None
