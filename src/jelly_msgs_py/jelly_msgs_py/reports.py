"""What the nodes report, as standard ROS 2 messages: swarm metrics, diagnostics and twin
events.

- **Metrics** -> ``sensor_msgs/JointState``: ``name[i]`` = metric name, ``position[i]`` =
  its float64 value, ``header.stamp`` = time; ``velocity`` and ``effort`` stay empty.
  Why JointState: it is the one standard message with a header (stamp), a list of names and
  a parallel float64 list, so the fields are named, typed and exact (float64, NaN allowed
  for "undefined"), and generic tools (PlotJuggler, rosbag exports) plot ``position`` by
  name. ``diagnostic_msgs/KeyValue`` would make every number a string, and
  ``std_msgs/Float64MultiArray`` has no stamp and its ``layout.dim`` labels describe array
  dimensions, not fields. The twin never publishes on ``/joint_states``, so no robot tool
  mistakes these for joints.
- **Diagnostics** -> ``diagnostic_msgs/DiagnosticStatus`` / ``DiagnosticArray`` helpers.
- **Twin events** -> ``std_msgs/String``: one line of text per event (``/jelly/twin/events``);
  String has no stamp, so a line names the times it is about.
"""

from __future__ import annotations

import array
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from jelly_msgs_py.conversions import make_header
from jelly_msgs_py.topics import TANK_FRAME

__all__ = ["diagnostic_array", "diagnostic_status", "diagnostic_values", "event_to_msg",
           "metrics_to_msg", "msg_to_metrics"]


# ---------------------------------------------------------------- metrics: JointState

def metrics_to_msg(metrics: Mapping[str, float], stamp: Time | float | None = None,
                   frame_id: str = TANK_FRAME) -> JointState:
    """JointState with name[] = metric names (in dict order), position[] = float64 values."""
    names, values = [], []
    for k, v in metrics.items():
        if not isinstance(k, str) or not k:
            raise ValueError(f"metric names must be non-empty strings, got {k!r}")
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"metric {k!r}: value {v!r} is not a number") from None
        names.append(k)
        values.append(fv)
    msg = JointState(header=make_header(stamp, frame_id))
    msg.name = names
    msg.position = array.array("d", values)
    return msg


def msg_to_metrics(msg: JointState) -> dict[str, float]:
    """{name: value} from a metrics JointState (NaN values are kept: "undefined")."""
    if len(msg.name) != len(msg.position):
        raise ValueError(f"metrics message has {len(msg.name)} names but {len(msg.position)} "
                         "values")
    if len(set(msg.name)) != len(msg.name):
        dup = sorted({n for n in msg.name if list(msg.name).count(n) > 1})
        raise ValueError(f"metrics message has duplicate names {dup}")
    return dict(zip(msg.name, np.asarray(msg.position, dtype=np.float64).tolist()))


# ---------------------------------------------------------------- diagnostics

_LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN,
           "ERROR": DiagnosticStatus.ERROR, "STALE": DiagnosticStatus.STALE}


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))  # shortest repr: parses back to the same float
    return str(v)


def diagnostic_status(name: str, level: str | int, message: str,
                      values: Mapping[str, Any] | None = None,
                      hardware_id: str = "") -> DiagnosticStatus:
    """A DiagnosticStatus; level 'OK' | 'WARN' | 'ERROR' | 'STALE' or the byte value."""
    if isinstance(level, str):
        if level.upper() not in _LEVELS:
            raise ValueError(f"diagnostic level {level!r}: expected one of {list(_LEVELS)}")
        lv = _LEVELS[level.upper()]
    elif isinstance(level, bytes):
        lv = level
    else:
        lv = bytes([int(level)])
    st = DiagnosticStatus(level=lv, name=name, message=message, hardware_id=hardware_id)
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
    return st


def diagnostic_array(statuses: Iterable[DiagnosticStatus],
                     stamp: Time | float | None = None) -> DiagnosticArray:
    return DiagnosticArray(header=make_header(stamp, ""), status=list(statuses))


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


# ---------------------------------------------------------------- twin events

def event_to_msg(line: str) -> String:
    """A String of one event line; ValueError for text that is not one line."""
    if not isinstance(line, str) or not line or "\n" in line:
        raise ValueError(f"an event is one non-empty line of text, got {line!r}")
    return String(data=line)
