"""The sim node's parameter bridge: every model parameter of ``params.Config`` as a ROS parameter
under its dotted name (unit, doc and range in the descriptor), and ROS parameter values back as
config updates.

Keys that ROS parameter files cannot hold as lists (``tank.obstacles``, ``flow.inlets``,
``flow.outlets``) are strings of YAML; an integer given for a float parameter is accepted.
"""

from __future__ import annotations

import json
import sys
import typing
from typing import Any

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from jelly_msgs_py.parameters import Spec, StartupError, declare, descriptor
from jelly_sim_node import params
from jelly_sim_node.simulation import LIVE_SECTIONS

_FLOAT_MAX = sys.float_info.max
_INT_MAX = 2**63 - 1


CONFIG_FILE: Spec = ("config_file", "", descriptor(
    "jelly-sim config YAML read before the ROS parameters ('' = embedded grid-1 defaults)",
    ParameterType.PARAMETER_STRING, read_only=True))


def is_live(key: str) -> bool:
    """True if a change of ``key`` applies to the running simulation (`LIVE_SECTIONS`)."""
    return key.split(".")[0] in LIVE_SECTIONS


def kind_of(annotation: Any) -> str:
    """'int', 'float', 'str', 'choice', 'pair' (2 floats) or 'yaml' for a config field."""
    if annotation is int:
        return "int"
    if annotation is float:
        return "float"
    if annotation is str:
        return "str"
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return "choice"
    if origin is tuple and typing.get_args(annotation) == (float, float):
        return "pair"
    return "yaml"


_ROS_TYPES = {"int": ParameterType.PARAMETER_INTEGER, "float": ParameterType.PARAMETER_DOUBLE,
              "str": ParameterType.PARAMETER_STRING, "choice": ParameterType.PARAMETER_STRING,
              "pair": ParameterType.PARAMETER_DOUBLE_ARRAY,
              "yaml": ParameterType.PARAMETER_STRING}


def to_ros_value(kind: str, value: Any) -> Any:
    """A config value (``Config.flat()`` form) as a ROS parameter value."""
    if kind == "int":
        return int(value)
    if kind == "float":
        return float(value)
    if kind == "pair":
        return [float(v) for v in value]
    if kind == "yaml":
        return json.dumps(value)
    return str(value)


def from_ros_value(kind: str, key: str, value: Any) -> Any:
    """A ROS parameter value as a config value; ValueError if a YAML string does not parse."""
    if kind == "pair":
        return [float(v) for v in value]
    if kind == "yaml":
        try:
            return params.parse_yaml(value) if value.strip() else []
        except yaml.YAMLError as exc:
            raise ValueError(f"{key} = {value!r}: not valid YAML ({exc})") from None
    return value


def model_descriptor(key: str, meta: dict[str, Any]) -> ParameterDescriptor:
    """Descriptor of one model parameter: doc, unit, symbol, when it applies, range."""
    kind = kind_of(meta["type"])
    unit = f" [{meta['unit']}]" if meta["unit"] and meta["unit"] != "1" else ""
    symbol = f" ({meta['symbol']})" if meta["symbol"] else ""
    when = "applies live" if is_live(key) else "takes effect at ~/reset"
    d = ParameterDescriptor(name=key, type=_ROS_TYPES[kind],
                            description=f"{meta['doc']}{unit}{symbol}; {when}")
    b = meta["bounds"]
    constraints = []
    for name, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
        if name in b:
            constraints.append(f"{op} {b[name]}")
    if kind == "choice":
        constraints.append("one of " + ", ".join(map(str, typing.get_args(meta["type"]))))
    if kind == "yaml":
        constraints.append("a YAML/JSON list")
    d.additional_constraints = ", ".join(constraints)
    lo = b.get("ge", b.get("gt"))
    hi = b.get("le", b.get("lt"))
    if kind == "float" and (lo is not None or hi is not None):
        # ROS ranges are closed; an open bound (gt/lt) is enforced by the config check.
        d.floating_point_range = [FloatingPointRange(
            from_value=float(lo) if lo is not None else -_FLOAT_MAX,
            to_value=float(hi) if hi is not None else _FLOAT_MAX, step=0.0)]
    elif kind == "int" and (lo is not None or hi is not None):
        d.integer_range = [IntegerRange(
            from_value=int(b["ge"] if "ge" in b else b["gt"] + 1) if lo is not None else -_INT_MAX,
            to_value=int(b["le"] if "le" in b else b["lt"] - 1) if hi is not None else _INT_MAX,
            step=0)]
    return d


class ModelParameters:
    """The model parameters of a node: declared on it (`declare`), and read back from a
    parameter update as config updates (`updates`)."""

    def __init__(self) -> None:
        self.table = params.parameter_table()
        self.kinds = {k: kind_of(m["type"]) for k, m in self.table.items()}

    def specs(self, cfg: params.Config | None = None) -> list[Spec]:
        """``(name, default, descriptor)`` of every model parameter, defaults from ``cfg``
        (the embedded grid-1 values if None)."""
        defaults = (cfg or params.Config()).flat()
        return [(key, to_ros_value(self.kinds[key], defaults[key]), model_descriptor(key, meta))
                for key, meta in self.table.items()]

    def declare(self, node: Node) -> params.Config:
        """Declare ``config_file`` (read-only) and every model parameter on ``node``, with
        the defaults of ``config_file`` (or the embedded grid-1 values); returns the config
        they make up, with the node's overrides (``--params-file``, ``-p``) applied.

        Raises StartupError saying why if the file or the resulting config is invalid."""
        path = declare(node, [CONFIG_FILE])["config_file"] or None
        try:
            base = params.load_config(path)
        except params.ConfigError as err:
            raise StartupError(f"config_file {path}: {err}") from None
        declared = declare(node, self.specs(base))
        try:
            values = {key: from_ros_value(self.kinds[key], key, value)
                      for key, value in declared.items()}
            return params.load_config(path, values)
        except (params.ConfigError, ValueError) as err:
            raise StartupError(str(err)) from None

    def updates(self, parameters: list[Parameter]) -> dict[str, Any]:
        """The model parameters among ``parameters`` as config updates ({dotted key: value});
        ValueError if a YAML string does not parse."""
        return {p.name: from_ros_value(self.kinds[p.name], p.name, p.value)
                for p in parameters if p.name in self.table}

    def __contains__(self, name: str) -> bool:
        return name in self.table
