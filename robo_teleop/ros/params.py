"""Parameters declared up front, with descriptors, ranges and choices.

A node lists its parameters as :class:`~robo_teleop.core.params.Param` rows
(its own, and :func:`~robo_teleop.core.params.params_of` its core object's
settings); :func:`declare_parameters` turns them into ``ParameterDescriptor`` s
(rcl itself enforces numeric ranges on every set, including ``--params-file``),
:func:`check_parameter` is the on-set validation for what rcl cannot express
(choices, finiteness), and :func:`unknown_overrides` names what a params file
set that the node does not declare.
"""
from __future__ import annotations

from collections.abc import Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from robo_teleop.core.params import Param, check_value

__all__ = [
    'Param',
    'check_parameter',
    'declare_parameters',
    'descriptor',
    'joint_array_reason',
    'unknown_overrides',
]


def descriptor(spec: Param) -> ParameterDescriptor:
    """The rcl descriptor of ``spec``: its description with the unit, range or choices."""
    text = spec.description + (f' [{spec.unit}]' if spec.unit else '')
    d = ParameterDescriptor(name=spec.name, description=text, read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.range is not None:
        lo, hi = spec.range
        if isinstance(spec.default, bool):
            raise TypeError(f'{spec.name}: a bool parameter has no range')
        if isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        d.additional_constraints = f'range [{lo}, {hi}]'
    return d


def declare_parameters(node: Node, params: Sequence[Param]) -> None:
    """Declare every row of ``params`` on ``node`` (overrides from --params-file apply)."""
    node.declare_parameters('', [(p.name, p.default, descriptor(p)) for p in params])


def check_parameter(spec: Param, param: Parameter) -> str | None:
    """The reason ``param`` is not acceptable for ``spec``, or None when it is."""
    return check_value(spec, param.value)


def unknown_overrides(node: Node) -> list[str]:
    """The names that ``--params-file`` (or ``-p``) gave ``node`` but it never declared."""
    given = getattr(node, '_parameter_overrides', {})
    return sorted(name for name in given
                  if not node.has_parameter(name) and not name.startswith('qos_overrides.'))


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
