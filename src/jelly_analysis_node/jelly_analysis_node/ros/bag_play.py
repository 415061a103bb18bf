"""`jelly-bag play`: a bag's messages republished on their topics, at their recorded pace,
with ``/clock``.

An adapter around :mod:`jelly_msgs_py.bags`: each message goes out as it was recorded (raw
CDR) on its topic, with the twin's QoS profile for a twin topic (``/jelly/tank`` latched) and
reliable, volatile otherwise. Bag time runs from the first message's log time at ``rate``
times the wall clock; ``/clock`` carries it every 1 / ``clock_rate`` s (wall) and before
every message, so nodes with ``use_sim_time`` follow the recording (the ``/clock`` messages
of the bag are not republished: this one replaces them). With ``loop`` the bag starts again
at its end, and bag time goes back to its start; without, the player exits at the end.

``topics`` plays only those (each must be in the bag); ``wait_for_subscribers`` N holds the
start until the player's publishers have N subscriptions in all, and 0.5 s more (discovery
runs both ways: samples sent before the other side has matched are lost).

/diagnostics (1 Hz wall): messages published, bag time, loops.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from jelly_analysis_node.ros.bag_record import message_class
from jelly_msgs_py import bags, qos, reports, topics
from jelly_msgs_py.parameters import StartupError, declare, descriptor

NODE_NAME = "jelly_bag_player"
TICK = 0.002  # [s] wall time between looks for due messages
SUBSCRIBER_SETTLE = 0.5  # [s] wall, see the module doc
LINGER = 1.0  # [s] wall the player stays after the last message: reliable samples still in flight
_S, _SA, _D, _I, _B = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_STRING_ARRAY,
                       ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER,
                       ParameterType.PARAMETER_BOOL)
PARAMETERS = (
    ("bag", "", descriptor("the bag to play: a rosbag2 folder or an .mcap file", _S,
                           read_only=True)),
    ("rate", 1.0, descriptor("bag seconds per wall second", _D, 1e-3, 1e3, read_only=True)),
    ("loop", False, descriptor("start again at the end of the bag", _B, read_only=True)),
    ("topics", [""], descriptor("topics to play; [''] = all", _SA, read_only=True)),
    ("clock_rate", 100.0, descriptor("/clock messages per wall second", _D, 1.0, 1e4,
                                     read_only=True)),
    ("wait_for_subscribers", 0, descriptor("start once the publishers have this many "
                                           "subscriptions in all (and 0.5 s more)", _I, 0,
                                           100000, integer=True, read_only=True)),
)


class PlayerNode(Node):
    """The player (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.p = declare(self, PARAMETERS)
        if not self.p["bag"]:
            raise StartupError("give the bag to play")
        try:
            self.bag = bags.Bag(self.p["bag"])
            names = self.bag.check_topics(t for t in self.p["topics"] if t) or list(
                self.bag.topics)
        except bags.BagError as err:
            raise StartupError(str(err)) from None
        self.names = [n for n in names if n != topics.CLOCK]
        self.pubs: dict[str, Any] = {}
        for name in self.names:
            msgtype = self.bag.topics[name].type
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                raise StartupError(f"{self.bag.path}: {name} has type {msgtype!r}, which this "
                                   "ROS installation does not know") from None
            try:
                profile = qos.qos_for(name)
            except KeyError:
                profile = qos.METRICS_QOS
            self.pubs[name] = self.create_publisher(cls, name, profile)
        self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        self.published = self.loops = 0
        self.bag_time: int | None = None  # [ns]
        self.finished_at: float | None = None  # monotonic
        self._matched_since: float | None = None
        self._start()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(TICK, self._tick, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        counts = sum(self.bag.topics[n].count for n in self.names)
        self.get_logger().info(f"playing {self.bag.path}: {counts} messages on "
                               f"{len(self.names)} topics at rate {self.p['rate']:g}"
                               + ("" if self.bag.complete else " (an unclosed bag: its "
                                  "complete chunks)"))

    def _start(self) -> None:
        self._messages: Iterator[bags.BagMessage] = self.bag.messages(self.names)
        self._next = next(self._messages, None)
        self._start_wall: float | None = None
        self._start_bag = self._last_log = self._next.log_time if self._next else 0
        self._clock_value = -1  # [ns] the last /clock sent
        self._last_clock = -1.0  # monotonic

    def _ready(self) -> bool:
        wanted = self.p["wait_for_subscribers"]
        if wanted <= 0:
            return True
        if sum(p.get_subscription_count() for p in self.pubs.values()) < wanted:
            self._matched_since = None
            return False
        if self._matched_since is None:
            self._matched_since = time.monotonic()
        return time.monotonic() - self._matched_since >= SUBSCRIBER_SETTLE

    def _publish_clock(self, ns: int) -> None:
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.pub_clock.publish(msg)
        self._clock_value, self._last_clock = ns, time.monotonic()

    def _tick(self) -> None:
        now = time.monotonic()
        if self.finished_at is not None and now - self.finished_at >= LINGER:
            rclpy.try_shutdown(context=self.context)
            return
        if self._start_wall is None:
            if not self._ready():
                return
            self._start_wall = now
        self.bag_time = self._start_bag + round((now - self._start_wall) * self.p["rate"] * 1e9)
        try:
            while self._next is not None and self._next.log_time <= self.bag_time:
                if self._next.log_time > self._clock_value:  # /clock first, as the sim does
                    self._publish_clock(self._next.log_time)
                self.pubs[self._next.topic].publish(self._next.data)
                self.published += 1
                self._last_log = self._next.log_time
                self._next = next(self._messages, None)
        except bags.BagError as err:
            self.get_logger().error(f"{err}; stopping")
            self._next = None
        if self._next is None:  # bag time stops at the end of the bag
            self.bag_time = self._last_log
        if now - self._last_clock >= 1.0 / self.p["clock_rate"]:
            self._publish_clock(max(self.bag_time, self._clock_value))
        if self._next is None and self.finished_at is None:
            if self.p["loop"]:
                self.loops += 1
                self._start()
                self._start_wall = now
            else:
                self.finished_at = now
                self.get_logger().info(f"finished: {self.published} messages published")

    def _publish_diagnostics(self) -> None:
        values = {"bag": str(self.bag.path), "complete": self.bag.complete,
                  "messages_published": self.published, "loops": self.loops,
                  "bag_time": (self.bag_time or 0) * 1e-9, "rate": self.p["rate"]}
        state = ("waiting for subscribers" if self._start_wall is None else
                 "finished" if self.finished_at is not None else "playing")
        status = reports.diagnostic_status(f"{self.get_name()}: {self.bag.path.name}", "OK",
                                           f"{state}: {self.published} messages published",
                                           values, hardware_id="jelly_twin")
        self.pub_diag.publish(reports.diagnostic_array([status], stamp=self.get_clock().now()))
