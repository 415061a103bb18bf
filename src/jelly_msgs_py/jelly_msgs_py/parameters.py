"""Parameter descriptors of the nodes: description, type and range in one call."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


def descriptor(description: str, type_: int, lo: float | None = None, hi: float | None = None,
               integer: bool = False, read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor; with ``lo``/``hi`` an integer or floating-point range."""
    d = ParameterDescriptor(description=description, type=type_, read_only=read_only)
    if lo is not None and integer:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    elif lo is not None:
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d
