"""`jelly-bag record`: the twin's topics into a rosbag2 bag (MCAP, CDR), stamped in sim time.

An adapter around :mod:`jelly_msgs_py.bags`: every message is stored as it travelled (raw
CDR, so any message type is recorded without code of its own) with the message definitions
of ROS 2 Jazzy, so Foxglove, rerun and ``ros2 bag`` open the bag as it is.

Topics: ``topics`` (the names given), or every ``/jelly/*`` topic, ``/clock`` and
``/diagnostics``. The graph is polled every ``discovery_period`` s (wall), so topics that
appear later are recorded from then on (a topic is taken once it has a publisher). Each is subscribed with the twin's QoS profile
(``jelly_msgs_py.qos``; a latched topic's stored sample is recorded too), a topic of another
node with the reliability and durability its publishers offer; a topic whose type is not a
standard Jazzy message is left out and named on /diagnostics.

Log time (the bag's timestamp of each message): the latest ``/clock`` (sim time) when
``clock`` is ``sim`` (a frame and the /clock sent before it can be taken in either order, so
a message can be dated a clock tick early); messages that arrive before the first ``/clock`` are held and written
with it (if none ever comes, with the wall time at the end); ``wall``: the system time.

Stopping: SIGINT or SIGTERM closes the bag (MCAP summary and ``metadata.yaml``). Every
``flush_period`` s (wall) the messages so far go to disk as a complete MCAP chunk, so a
recorder that is killed leaves a bag whose messages up to the last flush are read by
`jelly_msgs_py.bags.Bag` (and `jelly-bag play`, the bridge).

/diagnostics (1 Hz wall): messages per topic, held messages, topics left out, the bag.
"""

from __future__ import annotations

import importlib
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg

from jelly_msgs_py import bags, qos, reports, topics
from jelly_msgs_py.parameters import StartupError, declare, descriptor

NODE_NAME = "jelly_bag_recorder"
DEPTH = 100  # the recorder's queue per topic: it must not drop what a slow disk delays
MAX_HELD = 10000  # messages kept while waiting for the first /clock (the oldest go first)
_S, _SA, _D = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_STRING_ARRAY,
               ParameterType.PARAMETER_DOUBLE)
PARAMETERS = (
    ("out", "", descriptor("the bag folder to create (must not exist)", _S, read_only=True)),
    ("topics", [""], descriptor("topics to record; [''] = every /jelly/* topic, /clock and "
                                "/diagnostics", _SA, read_only=True)),
    ("clock", "sim", descriptor("log time: sim (the latest /clock) or wall (system time)", _S,
                                read_only=True)),
    ("discovery_period", 1.0, descriptor("seconds (wall) between looks for new topics", _D,
                                         0.05, 3600.0, read_only=True)),
    ("flush_period", 1.0, descriptor("seconds (wall) between writes of the messages so far "
                                     "to disk (what a killed recorder can lose)", _D, 0.05,
                                     3600.0, read_only=True)),
)


def message_class(msgtype: str) -> Any:
    """The Python class of a ROS interface name such as ``sensor_msgs/msg/PointCloud2``."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _valid_topic(name: str) -> bool:
    from rclpy.validate_full_topic_name import validate_full_topic_name

    try:
        return bool(validate_full_topic_name(name))
    except Exception:  # noqa: BLE001 - rclpy raises its own InvalidTopicNameException
        return False


class RecorderNode(Node):
    """The recorder (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.p = declare(self, PARAMETERS)
        self.wanted = [t for t in self.p["topics"] if t]
        bad = [t for t in self.wanted if not _valid_topic(t)]
        if bad:
            raise StartupError(f"topics: {', '.join(map(repr, bad))} not a topic name "
                               "(absolute, e.g. /jelly/sim/agents)")
        if self.p["clock"] not in ("sim", "wall"):
            raise StartupError(f"clock must be sim or wall, got {self.p['clock']!r}")
        if not self.p["out"]:
            raise StartupError("give the bag folder to create (--out DIR)")
        try:
            self.writer = bags.BagWriter(self.p["out"])
        except bags.BagError as err:
            raise StartupError(str(err)) from None
        self.sim_clock = self.p["clock"] == "sim"
        self.clock_ns: int | None = None  # latest /clock [ns]
        self.held: list[tuple[str, bytes]] = []
        self.held_dropped = 0
        self.left_out: dict[str, str] = {}  # topic -> why
        self._recording: dict[str, Any] = {}
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.p["discovery_period"], self._discover, clock=steady)
        self.create_timer(self.p["flush_period"], self._flush, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        if self.sim_clock and topics.CLOCK not in self._recorded_names():
            self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock_msg, qos.CLOCK_QOS)
        self._discover()
        which = ", ".join(self.wanted) or "every /jelly/* topic, /clock, /diagnostics"
        self.get_logger().info(f"recording into {self.writer.path} ({which}), "
                               f"log time {self.p['clock']}")

    def _recorded_names(self) -> list[str]:
        return self.wanted or list(bags.ALWAYS_RECORDED)

    # -- discovery --------------------------------------------------------------------------
    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._recording or name in self.left_out:
                continue
            if not (name in self.wanted if self.wanted else bags.recorded_by_default(name)):
                continue
            if self.count_publishers(name) == 0:  # only subscribed to so far
                continue
            msgtype = types[0]
            try:
                cls = message_class(msgtype)
                self.writer.add_topic(name, msgtype)
            except (bags.BagError, ImportError, AttributeError, ValueError) as err:
                self.left_out[name] = f"{msgtype}: {err}"
                self.get_logger().warning(f"not recording {name}: {self.left_out[name]}")
                continue
            self._recording[name] = self.create_subscription(
                cls, name, lambda raw, t=name: self._on_message(t, raw), self._qos_for(name),
                raw=True)
            self.get_logger().info(f"recording {name} ({msgtype})")

    def _qos_for(self, name: str) -> QoSProfile:
        try:
            base = qos.qos_for(name)
            reliability, durability = base.reliability, base.durability
        except KeyError:  # not a topic of the twin: what its publishers offer
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
            reliable = offered and all(q.reliability == ReliabilityPolicy.RELIABLE
                                       for q in offered)
            latched = offered and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                      for q in offered)
            reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
            durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
        # /clock keeps the last only: its value is the log time, and a queue of clock
        # messages behind the other topics' would date them too early
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if name == topics.CLOCK
                          else DEPTH, reliability=reliability, durability=durability)

    # -- messages ---------------------------------------------------------------------------
    def _on_clock_msg(self, msg: ClockMsg) -> None:
        self._set_clock(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _set_clock(self, ns: int) -> None:
        first = self.clock_ns is None
        self.clock_ns = ns if first else max(ns, self.clock_ns)
        if first:
            held, self.held = self.held, []
            for topic, raw in held:
                self.writer.write(topic, self.clock_ns, raw)

    def _on_message(self, topic: str, raw: bytes) -> None:
        if topic == topics.CLOCK and self.sim_clock:
            try:
                self._on_clock_msg(deserialize_message(raw, ClockMsg))
            except Exception as err:  # noqa: BLE001 - a bad /clock is left out, never fatal
                self.left_out.setdefault("/clock (unreadable message)", str(err))
        if not self.sim_clock:
            self.writer.write(topic, time.time_ns(), raw)
        elif self.clock_ns is None:
            if len(self.held) >= MAX_HELD:
                self.held.pop(0)
                self.held_dropped += 1
            self.held.append((topic, raw))
        else:
            self.writer.write(topic, self.clock_ns, raw)

    def _flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        """Write what is held (wall time if no /clock came) and close the bag."""
        if self.held:
            now = time.time_ns()
            for topic, raw in self.held:
                self.writer.write(topic, now, raw)
            self.held = []
        self.writer.close()
        counts = self.writer.counts
        self.get_logger().info(f"closed {self.writer.path}: {sum(counts.values())} messages "
                               f"on {len(counts)} topics")

    # -- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        counts = self.writer.counts
        values: dict[str, Any] = {f"messages {t}": n for t, n in sorted(counts.items())}
        values.update({"bag": str(self.writer.path), "messages": sum(counts.values()),
                       "log_time": self.p["clock"], "held_for_clock": len(self.held),
                       "held_dropped": self.held_dropped})
        level, message = "OK", f"{sum(counts.values())} messages on {len(counts)} topics"
        if self.left_out:
            values["left_out"] = "; ".join(f"{t}: {why}" for t, why in self.left_out.items())
            level, message = "WARN", f"{message}; {len(self.left_out)} topics left out"
        if self.sim_clock and self.clock_ns is None:
            message += f"; waiting for {topics.CLOCK} ({len(self.held)} messages held)"
        status = reports.diagnostic_status(f"{self.get_name()}: {self.writer.path.name}", level,
                                           message, values, hardware_id="jelly_twin")
        self.pub_diag.publish(reports.diagnostic_array([status], stamp=self.get_clock().now()))
