"""Parameters of the nodes: descriptors (description, type and range in one call), their
declaration, the refusal of unknown ones, and the ``--help`` text made from them.

Every node declares its parameters as a table of ``(name, default, descriptor)`` (`Spec`)
through `declare`, which takes an integer for a double parameter (``-p fps:=25``, ``ros2 param
set ... real_time_factor 0``) as the float it means. `spin.spin_until_shutdown` refuses to
start a node given a parameter it did not declare (`reject_unknown`) and prints `help_text`
for ``--help``.
"""

from __future__ import annotations

import difflib
import math
import weakref
from collections.abc import Iterable, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

#: A parameter of a node: name, default, descriptor.
Spec = tuple[str, Any, ParameterDescriptor]

_TYPE_NAMES = {ParameterType.PARAMETER_BOOL: "bool", ParameterType.PARAMETER_INTEGER: "int",
               ParameterType.PARAMETER_DOUBLE: "float", ParameterType.PARAMETER_STRING: "string",
               ParameterType.PARAMETER_DOUBLE_ARRAY: "float[]",
               ParameterType.PARAMETER_INTEGER_ARRAY: "int[]",
               ParameterType.PARAMETER_STRING_ARRAY: "string[]",
               ParameterType.PARAMETER_BOOL_ARRAY: "bool[]"}
_coercing: weakref.WeakSet[Node] = weakref.WeakSet()  # nodes with the int -> float callback


class StartupError(RuntimeError):
    """A node cannot start (an invalid parameter or configuration); the message says why."""


def descriptor(description: str, type_: int, lo: float | None = None, hi: float | None = None,
               integer: bool = False, read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor; with ``lo``/``hi`` an integer or floating-point range."""
    d = ParameterDescriptor(description=description, type=type_, read_only=read_only)
    if lo is not None and integer:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    elif lo is not None:
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


def _as_double(node: Node, parameter: Parameter) -> Parameter:
    """``parameter`` as a double if it is an integer for a declared double parameter."""
    if parameter.type_ != Parameter.Type.INTEGER or not node.has_parameter(parameter.name):
        return parameter
    if node.describe_parameter(parameter.name).type != ParameterType.PARAMETER_DOUBLE:
        return parameter
    return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))


def declare(node: Node, specs: Iterable[Spec]) -> dict[str, Any]:
    """Declare every ``(name, default, descriptor)`` on ``node``, overrides (``-p``,
    ``--params-file``) applied; an integer given for a double parameter, now or in a later
    update, is taken as a float. Returns ``{name: value}``. StartupError naming the parameter
    if an override has the wrong type or lies outside the range."""
    if node not in _coercing:
        node.add_pre_set_parameters_callback(lambda ps: [_as_double(node, p) for p in ps])
        _coercing.add(node)
    overrides = node._parameter_overrides  # rclpy keeps the command line's values here
    values = {}
    for name, default, desc in specs:
        given = overrides.get(name)
        if (given is not None and given.type_ == Parameter.Type.INTEGER
                and desc.type == ParameterType.PARAMETER_DOUBLE):
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
        try:
            values[name] = node.declare_parameter(name, default, desc).value
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterException) as err:
            raise StartupError(f"parameter {name}: {' '.join(str(err).split())}") from None
    return values


def reject_unknown(node: Node) -> None:
    """StartupError if ``node`` was given a parameter it has not declared, naming it and the
    nearest declared names (a misspelled parameter would otherwise be ignored)."""
    declared = set(node._parameters)
    unknown = sorted(set(node._parameter_overrides) - declared)
    if not unknown:
        return
    hints = []
    for name in unknown:
        near = difflib.get_close_matches(name, sorted(declared), n=3, cutoff=0.6)
        hints.append(f"'{name}'" + (f" (did you mean {', '.join(near)}?)" if near else ""))
    raise StartupError(f"unknown parameter{'s' if len(unknown) > 1 else ''} "
                       f"{', '.join(hints)}; --help lists the parameters")


def _range(d: ParameterDescriptor) -> str:
    """The allowed values of a descriptor as text ('' if unconstrained)."""
    if d.additional_constraints:
        return d.additional_constraints
    fmt = lambda v: "" if math.isinf(v) or abs(v) >= 1.7e308 or abs(v) >= 2**62 else f"{v:g}"
    for r in (*d.floating_point_range, *d.integer_range):
        lo, hi = fmt(r.from_value), fmt(r.to_value)
        if lo and hi:
            return f"{lo} .. {hi}"
        if lo or hi:
            return f">= {lo}" if lo else f"<= {hi}"
    return ""


def help_text(prog: str, summary: str, specs: Sequence[Spec]) -> str:
    """``--help`` of a node: how to set parameters and every parameter with its type,
    default, range and description (units in brackets)."""
    lines = [f"usage: {prog} [--ros-args -p NAME:=VALUE ... --params-file FILE]", ""]
    if summary:
        lines += [summary, ""]
    lines.append("parameters (name: type = default, allowed values; description):")
    for name, default, d in specs:
        allowed = _range(d)
        flags = ", read-only" if d.read_only else ""
        lines.append(f"  {name}: {_TYPE_NAMES.get(d.type, '?')} = {default!r}"
                     f"{', ' + allowed if allowed else ''}{flags}")
        lines.append(f"      {d.description}")
    return "\n".join(lines)


def markdown_table(specs: Sequence[Spec]) -> str:
    """Every parameter of a node as a markdown table (the README's), from the same table as
    its declaration and ``--help``."""
    lines = ["| parameter | type | default | allowed | description |",
             "| --- | --- | --- | --- | --- |"]
    for name, default, d in specs:
        lines.append(f"| `{name}` | {_TYPE_NAMES.get(d.type, '?')} | `{default!r}` | "
                     f"{_range(d)} | {d.description.replace('|', '/')} |")
    return "\n".join(lines)
