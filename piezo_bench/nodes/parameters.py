"""Node parameters from the core's frozen dataclasses: one read-only parameter per field.

Each parameter gets a descriptor with its unit (read off the field name's suffix, the
project's naming rule: ``resistance_ohm``, ``force_n``) and, where given, its range; the
dataclass itself validates the values, and a bad one stops the node with a message that
names the parameter (`NodeStartupError`, exit status 2).
"""

from __future__ import annotations

import types
import typing
from dataclasses import fields, is_dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from ..core import ParameterError

__all__ = ['NodeStartupError', 'declare_dataclass', 'declare_parameter']


class NodeStartupError(RuntimeError):
    """A node cannot start: bad parameters or configuration. Exits with status 2."""


_UNITS = (
    ('_n_s_per_m', 'N s/m'),
    ('_n_per_m', 'N/m'),
    ('_n_per_v', 'N/V'),
    ('_m_per_s', 'm/s'),
    ('_cycles_per_m', 'cycles/m'),
    ('_kg', 'kg'),
    ('_hz', 'Hz'),
    ('_ohm', 'Ohm'),
    ('_kohm', 'kOhm'),
    ('_m3', 'm^3'),
    ('_f', 'F'),
    ('_v', 'V'),
    ('_n', 'N'),
    ('_m', 'm'),
    ('_s', 's'),
)


def _unit(name: str) -> str:
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return '-'


def _base_type(annotation: Any) -> tuple[type, bool]:
    """(scalar type, optional) of a resolved dataclass field annotation."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _base_type(args[0])[0], True
    if origin is tuple:
        return tuple, False
    return annotation, False


def declare_parameter(node: Node, name: str, value: Any, description: str, bounds: tuple[float, float] | None) -> Any:
    """Declare one read-only parameter (range from ``bounds`` for a float or int); its value."""
    descriptor = ParameterDescriptor(description=description, read_only=True)
    if bounds is not None and isinstance(value, float):
        descriptor.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1])]
    elif bounds is not None and isinstance(value, int) and not isinstance(value, bool):
        descriptor.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]), step=1)]
    try:
        return node.declare_parameter(name, value, descriptor).value
    except Exception as exc:  # rclpy raises several types for a wrong type or range
        msg = f'parameter {name}: {exc}'
        raise NodeStartupError(msg) from exc


def declare_dataclass(
    node: Node,
    cls: type,
    prefix: str = '',
    ranges: dict[str, tuple[float, float]] | None = None,
    given: dict[str, Any] | None = None,
) -> Any:
    """Declare one read-only parameter per field of the frozen dataclass ``cls`` and build it.

    Nested dataclasses become ``prefix.field.sub`` parameters; ``tuple[float, ...]`` fields are
    DOUBLE_ARRAY parameters; an optional float is 0.0 when unset. Fields in ``given`` are not
    declared but take its value (a node's own ``sample_rate_hz``, declared once for every
    node). The dataclass validates the values: a bad one raises `NodeStartupError` naming
    the parameter.
    """
    assert is_dataclass(cls)
    defaults = cls()
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for item in fields(cls):
        if given and item.name in given:
            kwargs[item.name] = given[item.name]
            continue
        name = f'{prefix}{item.name}'
        default = getattr(defaults, item.name)
        if is_dataclass(default):
            kwargs[item.name] = declare_dataclass(node, type(default), f'{name}.', ranges)
            continue
        kind, optional = _base_type(hints[item.name])
        description = f'{item.name.replace("_", " ")} [{_unit(item.name)}]' + (' (0 = unset)' if optional else '')
        if kind is tuple:
            value = [float(v) for v in default]
        elif optional:
            value = 0.0 if default is None else float(default)
        elif kind is float:
            value = float(default)
        else:
            value = default
        declared = declare_parameter(node, name, value, description, (ranges or {}).get(item.name))
        if kind is tuple:
            declared = tuple(float(v) for v in declared)
        elif optional and declared == 0.0:
            declared = None
        kwargs[item.name] = declared
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        name, _, rest = str(exc).partition(' ')
        if rest and name in kwargs:  # the dataclass named its field: name the node's parameter
            msg = f'parameter {prefix}{name} {rest}'
        else:  # a rule over several fields (a battery voltage without a battery, say)
            msg = f'invalid {prefix.rstrip(".") + " " if prefix else ""}parameters: {exc}'
        raise NodeStartupError(msg) from exc
