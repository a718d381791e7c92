"""Declaring a node's parameter table (:mod:`cmas_common.parameters`) on an rclpy node.

:func:`declare` gives every entry a ``ParameterDescriptor`` (its description with the unit, its
range as ``floating_point_range`` / ``integer_range``, ``read_only``, ``additional_constraints``)
and declares it statically typed, so ``ros2 param describe`` documents it and rclpy refuses a
value of another type or out of the range, from a ``--params-file`` or ``ros2 param set``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from cmas_common.parameters import ParameterSpec

__all__ = ["declare", "descriptor"]

_TYPES = {
    "bool": Parameter.Type.BOOL,
    "integer": Parameter.Type.INTEGER,
    "double": Parameter.Type.DOUBLE,
    "string": Parameter.Type.STRING,
    "bool_array": Parameter.Type.BOOL_ARRAY,
    "integer_array": Parameter.Type.INTEGER_ARRAY,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "string_array": Parameter.Type.STRING_ARRAY,
}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of one table entry."""
    out = ParameterDescriptor(description=spec.text, read_only=spec.read_only, additional_constraints=spec.constraints)
    if spec.range is not None:
        low, high = spec.range
        if spec.kind.startswith("integer"):
            out.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            out.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return out


def declare(node: Node, table: Iterable[ParameterSpec]) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node`` (the node's overrides, from its
    ``--params-file``, first) and return their values by name; a parameter declared without a
    default and not given is None. A value rclpy refuses (wrong type, out of range) is a
    ``ValueError`` naming the parameter, what it expects and what it got."""
    values: dict[str, Any] = {}
    for spec in table:
        default = _TYPES[spec.kind] if spec.default is None else spec.default
        try:
            parameter = node.declare_parameter(spec.name, default, descriptor(spec))
        except InvalidParameterTypeException as exc:
            raise ValueError(f"{spec.name}: expected a {spec.kind.replace('_', ' ')} ({spec.text}); {exc}") from None
        except InvalidParameterValueException as exc:
            raise ValueError(f"{spec.name}: {_range_text(spec)}; {exc}") from None
        values[spec.name] = parameter.value
    return values


def _range_text(spec: ParameterSpec) -> str:
    if spec.range is None:
        return f"refused ({spec.text})"
    return f"expected a value in [{spec.range[0]:g}, {spec.range[1]:g}]{' ' + spec.unit if spec.unit else ''}"
