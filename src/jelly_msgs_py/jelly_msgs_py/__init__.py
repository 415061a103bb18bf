"""jelly_msgs_py: topic names, QoS profiles and numpy <-> standard ROS 2 message conversions.

``jelly_msgs_py.topics`` is ROS-free; ``qos`` and ``conversions`` need rclpy and the message
packages, so they are imported on first use: ``from jelly_msgs_py import agents_to_cloud``
works, and ``import jelly_msgs_py`` alone does not import rclpy.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import topics
from .topics import TANK_FRAME, TOPICS

_LAZY = {
    "qos": ("SENSOR_QOS", "LATCHED_QOS", "METRICS_QOS", "CLOCK_QOS", "DIAGNOSTICS_QOS",
            "PROFILES", "qos_for"),
    "conversions": (
        "AGENT_DTYPE", "AgentArrays", "TankGeometry", "check_finite", "to_stamp",
        "stamp_to_sec", "make_header", "agents_to_cloud", "cloud_to_array", "cloud_to_agents",
        "agents_to_posearray", "posearray_to_agents", "grid_to_image", "image_to_grid",
        "flow_to_image", "image_to_flow", "mac_to_centres", "tank_to_occupancy",
        "occupancy_to_tank", "metrics_to_msg", "msg_to_metrics", "diagnostic_status",
        "diagnostic_array", "diagnostic_values"),
}
_WHERE = {name: mod for mod, names in _LAZY.items() for name in names}

__all__ = [
    "AGENT_DTYPE",
    "CLOCK_QOS",
    "DIAGNOSTICS_QOS",
    "LATCHED_QOS",
    "METRICS_QOS",
    "PROFILES",
    "SENSOR_QOS",
    "TANK_FRAME",
    "TOPICS",
    "AgentArrays",
    "TankGeometry",
    "agents_to_cloud",
    "agents_to_posearray",
    "check_finite",
    "cloud_to_agents",
    "cloud_to_array",
    "conversions",
    "diagnostic_array",
    "diagnostic_status",
    "diagnostic_values",
    "flow_to_image",
    "grid_to_image",
    "image_to_flow",
    "image_to_grid",
    "mac_to_centres",
    "make_header",
    "metrics_to_msg",
    "msg_to_metrics",
    "occupancy_to_tank",
    "posearray_to_agents",
    "qos",
    "qos_for",
    "stamp_to_sec",
    "tank_to_occupancy",
    "to_stamp",
    "topics",
]
assert set(__all__) == {"topics", "TANK_FRAME", "TOPICS", *_LAZY, *_WHERE}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
