"""`jelly-dashboard`: a rerun recording of the running twin, live or saved.

Subscribes to the twin's topics and logs them with ``jelly_analysis_node.viz.rerun_log`` (the layout
and blueprint that ``jelly-sim run --rrd`` writes too), on the ``sim_time`` timeline of the
message stamps::

    jelly-dashboard --save run.rrd                  # a file (finalised on Ctrl-C / SIGTERM)
    jelly-dashboard --connect                       # a viewer already running (`rerun`)
    jelly-dashboard --connect rerun+http://127.0.0.1:9876/proxy --save run.rrd
    jelly-dashboard --serve [--port 9876]           # viewers connect to this node
    jelly-dashboard --serve-web [--port 9090]       # a browser opens the printed URL
    jelly-dashboard --spawn                         # start a local viewer
    jelly-dashboard --save run.rrd --ros-args -p cluster_radius:=1.0

Topics: /jelly/tank (walls), /jelly/sim/agents, /jelly/observed/agents (points with heading
arrows, coloured by cluster), /jelly/sim/tracer (heat map), /jelly/sim/flow (arrows),
/jelly/sim/metrics, /jelly/observed/metrics, /jelly/comparison (time series),
/jelly/forecast/metrics (the forecast's mean and range in the plot of each metric, at its
valid time), /jelly/forecast/skill (time series), /jelly/twin/events (syncs, calibrations,
forecasts) and /diagnostics (status changes), both to the event log.

Publishes /diagnostics (1 Hz wall time): per agent stream (sim, observed) the frames received,
logged and skipped by ``max_rate``, the clouds that could not be read, and ``log_ms_mean``, the
mean wall time of logging one agent frame; and the messages logged of every other topic, with
all the errors.

Parameters: ``cluster_radius`` [m] (0: 0.5 m up to a 60 m tank, else 1 m), ``tracer_scale``
(phi at the top of the colour map, 1), ``flow_scale`` [s] (arrow length per speed; 0 = ten
cells per m/s), ``max_rate`` (agent frames logged per second of stamp time and stream; 0 =
every frame), ``max_headings`` (heading arrows per frame and stream at most, 2000: beyond,
every k-th agent has one; every agent's point is drawn).

Served recordings (``--serve``, ``--serve-web``) listen on 127.0.0.1 only; the node logs the
relay's URI and the web viewer's URL at start-up.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import Image, JointState, PointCloud2
from std_msgs.msg import String

from jelly_analysis_node.viz.rerun_log import MAX_HEADINGS, WEB_PORT, TwinLogger
from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_msgs_py.parameters import StartupError
from jelly_msgs_py.spin import spin_until_shutdown

NODE_NAME = "jelly_dashboard"
STREAMS = ("sim", "observed")
_LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
_TEXT_LEVELS = {"OK": "INFO", "WARN": "WARN", "ERROR": "ERROR", "STALE": "WARN"}


def _descriptor(description: str, lo: float, hi: float) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=description, type=ParameterType.PARAMETER_DOUBLE, read_only=True,
        floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)])


class DashboardNode(Node):
    """Subscribes to the twin and logs every message into a `TwinLogger`."""

    def __init__(self, logger_factory, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameter("cluster_radius", 0.0, _descriptor(
            "R_c [m] of the cluster colours; 0 = 0.5 m up to a 60 m tank, else 1 m", 0.0, 1e6))
        self.declare_parameter("tracer_scale", 1.0, _descriptor(
            "tracer phi at the top of the colour map", 1e-9, 1e9))
        self.declare_parameter("flow_scale", 0.0, _descriptor(
            "flow arrow length per speed [s]; 0 = ten cells per m/s", 0.0, 1e9))
        self.declare_parameter("max_rate", 0.0, _descriptor(
            "agent frames logged per second of stamp time, per stream; 0 = every frame",
            0.0, 1e6))
        self.declare_parameter("max_headings", MAX_HEADINGS, ParameterDescriptor(
            description="heading arrows drawn per frame and stream at most (every k-th agent "
                        "beyond; the points are all drawn); 0 = none",
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=10_000_000, step=1)]))
        get = lambda n: float(self.get_parameter(n).value)
        self.max_rate = get("max_rate")
        self.rerun: TwinLogger = logger_factory(
            cluster_radius=get("cluster_radius") or None, tracer_scale=get("tracer_scale"),
            flow_scale=get("flow_scale") or None,
            max_headings=int(self.get_parameter("max_headings").value))
        if self.rerun.relay_uri:
            self.get_logger().info(f"rerun relay: {self.rerun.relay_uri}")
        if self.rerun.viewer_url:
            self.get_logger().info(f"web viewer: {self.rerun.viewer_url}")
        self.counts = {"tank": 0, "sim": 0, "observed": 0, "tracer": 0, "flow": 0,
                       "metrics": 0, "comparison": 0, "forecasts": 0, "skills": 0,
                       "events": 0, "errors": 0}
        self._last_agents = {"sim": -math.inf, "observed": -math.inf}
        self.agent_counts = {s: {"received": 0, "skipped": 0, "malformed": 0, "log_s": 0.0}
                             for s in STREAMS}
        self._last_error = ""
        self._diag_levels: dict[str, int] = {}

        sensor = qos.SENSOR_QOS
        self.create_subscription(OccupancyGrid, topics.TANK, self._on_tank, qos.LATCHED_QOS)
        self.create_subscription(PointCloud2, topics.SIM_AGENTS,
                                 lambda m: self._on_agents("sim", m), sensor)
        self.create_subscription(PointCloud2, topics.OBSERVED_AGENTS,
                                 lambda m: self._on_agents("observed", m), sensor)
        self.create_subscription(Image, topics.SIM_TRACER, self._on_tracer, sensor)
        self.create_subscription(Image, topics.SIM_FLOW, self._on_flow, sensor)
        for stream, topic in (("sim", topics.SIM_METRICS),
                              ("observed", topics.OBSERVED_METRICS)):
            self.create_subscription(JointState, topic,
                                     lambda m, s=stream: self._on_metrics(s, m),
                                     qos.METRICS_QOS)
        self.create_subscription(JointState, topics.COMPARISON, self._on_comparison,
                                 qos.METRICS_QOS)
        for topic, log, count in ((topics.FORECAST_METRICS, self.rerun.log_forecast, "forecasts"),
                                  (topics.FORECAST_SKILL, self.rerun.log_skill, "skills")):
            self.create_subscription(JointState, topic,
                                     lambda m, t=topic, f=log, c=count: self._on_values(t, f, c, m),
                                     qos.METRICS_QOS)
        self.create_subscription(String, topics.TWIN_EVENTS, self._on_event, qos.METRICS_QOS)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                 qos.DIAGNOSTICS_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _failed(self, what: str, err: Exception) -> None:
        self.counts["errors"] += 1
        self._last_error = f"{what}: {err}"
        self.get_logger().warning(f"{what}: {err}", throttle_duration_sec=5.0)

    def _on_tank(self, msg: OccupancyGrid) -> None:
        try:
            geo = cv.occupancy_to_tank(msg)
        except ValueError as err:
            return self._failed(topics.TANK, err)
        self.rerun.log_tank(geo.solid, geo.dx, geo.origin, time=cv.stamp_to_sec(msg.header.stamp))
        self.counts["tank"] += 1

    def _on_agents(self, stream: str, msg: PointCloud2) -> None:
        c = self.agent_counts[stream]
        c["received"] += 1
        t = cv.stamp_to_sec(msg.header.stamp)
        last = self._last_agents[stream]
        if self.max_rate > 0 and last <= t < last + 1.0 / self.max_rate - 1e-9:
            c["skipped"] += 1
            return
        try:
            a = cv.cloud_to_agents(msg)
        except ValueError as err:
            c["malformed"] += 1
            return self._failed(f"{stream} agents", err)
        t0 = time.perf_counter()
        self.rerun.log_agents(stream, t, a.positions, a.theta, a.ids)
        c["log_s"] += time.perf_counter() - t0
        self._last_agents[stream] = t
        self.counts[stream] += 1

    def _on_tracer(self, msg: Image) -> None:
        try:
            self.rerun.log_tracer(cv.stamp_to_sec(msg.header.stamp), cv.image_to_grid(msg))
        except ValueError as err:
            return self._failed(topics.SIM_TRACER, err)
        self.counts["tracer"] += 1

    def _on_flow(self, msg: Image) -> None:
        try:
            u, v = cv.image_to_flow(msg)
        except ValueError as err:
            return self._failed(topics.SIM_FLOW, err)
        self.rerun.log_flow(cv.stamp_to_sec(msg.header.stamp), u, v)
        self.counts["flow"] += 1

    def _on_metrics(self, stream: str, msg: JointState) -> None:
        try:
            values = reports.msg_to_metrics(msg)
        except ValueError as err:
            return self._failed(f"{stream} metrics", err)
        self.rerun.log_metrics(stream, cv.stamp_to_sec(msg.header.stamp), values)
        self.counts["metrics"] += 1

    def _on_comparison(self, msg: JointState) -> None:
        try:
            values = reports.msg_to_metrics(msg)
        except ValueError as err:
            return self._failed(topics.COMPARISON, err)
        self.rerun.log_comparison(cv.stamp_to_sec(msg.header.stamp), values)
        self.counts["comparison"] += 1

    def _on_values(self, topic: str, log, count: str, msg: JointState) -> None:
        try:
            values = reports.msg_to_metrics(msg)
        except ValueError as err:
            return self._failed(topic, err)
        log(cv.stamp_to_sec(msg.header.stamp), values)
        self.counts[count] += 1

    def _on_event(self, msg: String) -> None:
        # Events carry no stamp: they go on the timeline at the newest agent frame's.
        self.rerun.log_event(max(0.0, *self._last_agents.values()), msg.data)
        self.counts["events"] += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        t = cv.stamp_to_sec(msg.header.stamp)
        for status in msg.status:
            level = int.from_bytes(status.level, "little") if isinstance(status.level, bytes) \
                else int(status.level)
            if self._diag_levels.get(status.name, 0) != level or (
                    status.name not in self._diag_levels and level != 0):
                name = _LEVEL_NAMES.get(level, str(level))
                self.rerun.log_event(t, f"{status.name}: {name}: {status.message}",
                                     _TEXT_LEVELS.get(name, "INFO"))
            self._diag_levels[status.name] = level

    def _publish_diagnostics(self) -> None:
        statuses = []
        for stream in STREAMS:
            c, logged = self.agent_counts[stream], self.counts[stream]
            level, message = "OK", f"{logged} frames logged"
            if c["malformed"]:
                level, message = "WARN", f"{message}; {c['malformed']} clouds unreadable"
            elif c["received"] == 0:
                message = "no frame received yet"
            statuses.append(reports.diagnostic_status(
                f"{self.get_name()}: {stream} agents", level, message, {
                    "frames_received": c["received"], "frames_logged": logged,
                    "frames_skipped_max_rate": c["skipped"], "frames_malformed": c["malformed"],
                    "log_ms_mean": 1e3 * c["log_s"] / logged if logged else math.nan,
                }, hardware_id="jelly_twin"))
        others = {k: v for k, v in self.counts.items() if k not in (*STREAMS, "errors")}
        errors = self.counts["errors"]
        statuses.append(reports.diagnostic_status(
            f"{self.get_name()}: recording", "WARN" if errors else "OK",
            f"{errors} messages not logged: {self._last_error}" if errors
            else f"{sum(others.values())} other messages logged",
            {**{f"{k}_logged": v for k, v in others.items()}, "errors": errors,
             "last_error": self._last_error}, hardware_id="jelly_twin"))
        self.pub_diag.publish(reports.diagnostic_array(statuses, stamp=self.get_clock().now()))


class _Parser(argparse.ArgumentParser):
    """Bad options are one line naming the culprit (argparse adds the usage before it)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message}\n")


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = 0
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"not a TCP port (1..65535): {text!r}")
    return port


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jelly-dashboard", description=__doc__.split("\n\n")[0],
                epilog="ROS arguments follow --ros-args.")
    p.add_argument("--save", metavar="RUN.rrd", help="write the recording to this file")
    p.add_argument("--connect", nargs="?", const="", metavar="URL",
                   help="stream to a running viewer (default rerun+http://127.0.0.1:9876/proxy)")
    served = p.add_mutually_exclusive_group()
    served.add_argument("--serve", action="store_true",
                        help="serve the recording over gRPC on 127.0.0.1 (a rerun relay)")
    served.add_argument("--serve-web", action="store_true",
                        help="serve the recording to browsers: rerun's web viewer on "
                             f"http://127.0.0.1:PORT (default {WEB_PORT}) and its relay")
    p.add_argument("--port", type=_port, default=None,
                   help=f"the port served: gRPC with --serve (9876), HTTP with --serve-web "
                        f"({WEB_PORT})")
    p.add_argument("--spawn", action="store_true", help="start a local rerun viewer")
    p.add_argument("--recording-id", default=None, help="rerun recording id (default random)")
    return p


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    parser = build_parser()
    options = parser.parse_args(remove_ros_args(args=argv)[1:])
    if not (options.save or options.connect is not None or options.serve or options.serve_web
            or options.spawn):
        parser.error("give --save, --connect, --serve, --serve-web or --spawn")
    if options.port is not None and not (options.serve or options.serve_web):
        parser.error("--port goes with --serve or --serve-web")

    def factory(**kw: Any) -> TwinLogger:
        try:
            return TwinLogger.open(save=options.save, connect=options.connect,
                                   serve=options.serve, serve_port=options.port,
                                   serve_web=options.serve_web, web_port=options.port,
                                   spawn=options.spawn, recording_id=options.recording_id, **kw)
        except OSError as err:
            raise StartupError(f"cannot serve the recording ({err}); pick a free --port") \
                from None

    return spin_until_shutdown(lambda: DashboardNode(factory), argv,
                               on_close=lambda node: node.rerun.close())


if __name__ == "__main__":
    sys.exit(main())
