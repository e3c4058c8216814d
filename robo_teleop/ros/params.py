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
