"""A node's parameters as one table: name, default, description, unit, range, read-only (ROS-free).

Each node keeps a table of :class:`ParameterSpec` beside it; :func:`cmas_common.declaration.declare`
declares the table on the node with a ``ParameterDescriptor`` per entry (so ``ros2 param describe``
documents it and rclpy refuses a wrong type or a value out of range), and the scenario layer
takes the node's defaults from the same table (:func:`default`) and writes values of the declared
types (:func:`as_declared`). This module imports no ROS package: the scenario layer is ROS-free.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["KINDS", "ParameterSpec", "Table", "as_declared", "default", "defaults", "flat_names", "spec_of"]

#: The parameter types a table names (rcl_interfaces/ParameterType without the byte array).
KINDS = ("bool", "integer", "double", "string", "bool_array", "integer_array", "double_array", "string_array")

#: The span of a ROS time in seconds (int64 nanoseconds).
ROS_TIME_SPAN_S = 9_223_372_036.0


def _kind_of(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)) and value:
        return _kind_of(value[0]) + "_array"
    raise ValueError(f"no parameter type for the default {value!r}: give the kind")


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter of a node.

    ``default`` None declares the parameter by its ``kind`` alone: it has no value until one is
    given (an optional section, or a value that depends on others, as the simulator's
    ``clock_rate``); ``range`` is inclusive ``(low, high)`` for an integer or a double (rclpy checks
    no array against a range: say it in ``constraints``); ``unit`` goes
    into the description; ``constraints`` says in words what else is checked (``choices``...);
    ``read_only`` is True for a parameter read once at start (setting it later would change
    nothing, so rclpy refuses it)."""

    name: str
    default: Any
    description: str
    unit: str = ""
    range: tuple[float, float] | None = None
    read_only: bool = True
    kind: str = ""
    constraints: str = ""

    def __post_init__(self) -> None:
        kind = self.kind or _kind_of(self.default)
        if kind not in KINDS:
            raise ValueError(f"{self.name}: unknown parameter kind {kind!r} (one of {', '.join(KINDS)})")
        object.__setattr__(self, "kind", kind)
        if self.range is not None and kind not in ("integer", "double"):  # rclpy checks scalars only
            raise ValueError(f"{self.name}: a range needs an integer or a double, not a {kind}")
        if not self.description:
            raise ValueError(f"{self.name}: every parameter has a description")

    @property
    def text(self) -> str:
        """The description as ``ros2 param describe`` shows it (the unit in brackets)."""
        return f"{self.description} [{self.unit}]" if self.unit else self.description

    def coerce(self, value: Any) -> Any:
        """``value`` as a value of this parameter's kind where that is exact (a whole number for
        a double, 1.0 for an integer); anything else is returned as it is, for rclpy to refuse."""
        scalar = self.kind.removesuffix("_array")
        if self.kind.endswith("_array") and isinstance(value, (list, tuple)):
            return [_coerce(scalar, v) for v in value]
        return _coerce(scalar, value)


def _coerce(kind: str, value: Any) -> Any:
    if isinstance(value, bool):
        return value
    if kind == "double" and isinstance(value, int):
        return float(value)
    if kind == "integer" and isinstance(value, float) and math.isfinite(value) and value == int(value):
        return int(value)
    return value


#: A node's parameters, in declaration order.
Table = tuple[ParameterSpec, ...]


def spec_of(table: Iterable[ParameterSpec], name: str) -> ParameterSpec:
    """The entry ``name`` of ``table`` (``KeyError`` naming it otherwise)."""
    for spec in table:
        if spec.name == name:
            return spec
    raise KeyError(f"no parameter {name!r} in the table")


def default(table: Iterable[ParameterSpec], name: str) -> Any:
    """The default of the parameter ``name`` (``KeyError`` if it has none)."""
    value = spec_of(table, name).default
    if value is None:
        raise KeyError(f"parameter {name!r} has no default")
    return value


def defaults(table: Iterable[ParameterSpec]) -> dict[str, Any]:
    """Every default of ``table`` by name (parameters without one left out)."""
    return {spec.name: spec.default for spec in table if spec.default is not None}


def flat_names(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A node's nested parameters by the names ROS gives them (``{"reference": {"radius": 2}}``
    -> ``{"reference.radius": 2}``)."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, Mapping):
            flat.update(flat_names(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def as_declared(table: Iterable[ParameterSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` (a node's parameters, nested sections allowed: ``{"reference": {"radius": 2}}``)
    with every number of a parameter ``table`` declares in its declared kind (``2`` -> ``2.0``
    for a double): what a ``--params-file`` must hold for rclpy to accept it. Names the table
    does not know are left as they are."""
    specs = {spec.name: spec for spec in table}

    def walk(prefix: str, mapping: Mapping[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in mapping.items():
            name = f"{prefix}{key}"
            if isinstance(value, Mapping):
                out[key] = walk(name + ".", value)
            else:
                out[key] = specs[name].coerce(value) if name in specs else value
        return out

    return walk("", values)
