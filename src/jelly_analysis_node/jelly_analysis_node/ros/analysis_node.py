"""`jelly-analysis-node`: the swarm statistics of every frame, for the simulated and the
observed swarm, and their comparison.

An adapter around :class:`.statistics.SwarmStatistics` (the library ``jelly-sim analyze``
uses) and :mod:`.comparison`: agent clouds in, ``JointState`` metrics out, stamped with the
frame's stamp.

Run beside the simulation (``use_sim_time`` makes its own clock, used only for
/diagnostics stamps, follow /clock)::

    jelly-analysis-node --ros-args -p use_sim_time:=true

Subscribes
    /jelly/sim/agents and /jelly/observed/agents (PointCloud2, best effort), /jelly/sim/tracer
    (Image 32FC1: the tracer whose stamp is the latest not after the frame's is used for the
    sim frame; observed frames have no tracer), /jelly/tank (latched OccupancyGrid: the tank
    for the tracer ratio and density maps).

Publishes
    /jelly/sim/metrics, /jelly/observed/metrics (JointState: ``name[]`` = the per-frame series of
    ``statistics.SERIES`` plus ``mean_nearest_distance`` [m] and ``tracer_time`` [s], the stamp
    of the tracer used, NaN if none), /jelly/comparison (``comparison.COMPARISON_SERIES``, once
    both streams have a frame, at ``comparison_rate``), /diagnostics (1 Hz wall time: frames
    received, analysed, skipped, malformed, compute time).

Parameters
    ``streams`` (["sim", "observed"]), ``cluster_radius`` [m] (0: 0.5 m for tanks up to 60 m,
    else 1 m, the paper's R_c), ``n_nearest`` (6), ``m_nearest`` (24), ``voronoi`` (true),
    ``voronoi_max_agents`` (20000: larger frames skip the Voronoi variants, which would cost
    most of the analysis of 10^5 agents), ``tank_size`` [m] and ``tank_cells`` (used instead of /jelly/tank when tank_size > 0),
    ``max_rate`` (frames analysed per second of stamp time and stream; 0 = every frame),
    ``comparison_window`` [s] (60), ``comparison_rate`` [Hz of stamp time] (1; 0 = with every
    frame). A frame that cannot be read is counted (malformed) and skipped, never fatal.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState, PointCloud2

from jelly_analysis_node import comparison
from jelly_analysis_node.statistics import (
    M_NEAREST,
    N_NEAREST,
    SERIES,
    SwarmStatistics,
    TankGeometry,
    default_cluster_radius,
)
from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_msgs_py.parameters import declare, descriptor
from jelly_msgs_py.spin import spin_until_shutdown

NODE_NAME = "jelly_analysis_node"
STREAMS = ("sim", "observed")
#: Names published on the metrics topics, in order.
METRIC_NAMES = (*SERIES, "mean_nearest_distance", "tracer_time")
TRACER_BUFFER = 8
VORONOI_MAX_AGENTS = 20_000


def frame_metrics(statistics: SwarmStatistics, positions: np.ndarray,
                  tracer: np.ndarray | None = None, tracer_time: float = math.nan
                  ) -> tuple[dict[str, float], Any]:
    """The published values of one frame (see module doc) and the FrameMetrics."""
    m = statistics.compute(positions, tracer)
    values = m.scalars()
    values["mean_nearest_distance"] = float(m.mean_nearest_distance)
    values["tracer_time"] = float(tracer_time) if tracer is not None else math.nan
    return values, m


class _StreamCounters:
    def __init__(self) -> None:
        self.received = self.analysed = self.skipped = self.malformed = 0
        self.last_stamp = -math.inf
        self.compute_ms = math.nan
        self.last_error = ""


_D, _I = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER
#: (name, default, descriptor) of every parameter.
PARAMETERS = (
    ("streams", list(STREAMS), descriptor(
        "streams to analyse: sim, observed", ParameterType.PARAMETER_STRING_ARRAY,
        read_only=True)),
    ("cluster_radius", 0.0, descriptor(
        "R_c [m]: agents closer than this are linked into clusters; 0 = 0.5 m for tanks "
        "up to 60 m, else 1 m", _D, 0.0, 1e6)),
    ("n_nearest", N_NEAREST, descriptor(
        "n of R_n (nearest neighbours)", _I, 1, 1000, integer=True)),
    ("m_nearest", M_NEAREST, descriptor(
        "m of Hex_m (nearest neighbours)", _I, 1, 1000, integer=True)),
    ("voronoi", True, descriptor(
        "also R and Hex over the Delaunay (Voronoi) neighbours", ParameterType.PARAMETER_BOOL)),
    ("voronoi_max_agents", VORONOI_MAX_AGENTS, descriptor(
        "frames of more agents skip the Voronoi variants (NaN): their triangulation costs "
        "several times the rest", _I, 0, 100_000_000, integer=True)),
    ("tank_size", 0.0, descriptor(
        "tank edge [m] used instead of /jelly/tank when > 0", _D, 0.0, 1e6)),
    ("tank_cells", 41, descriptor(
        "grid cells per side with tank_size (outer ring = wall)", _I, 3, 100000,
        integer=True)),
    ("max_rate", 0.0, descriptor(
        "frames analysed per second of stamp time, per stream; 0 = every frame", _D, 0.0,
        1e6)),
    ("comparison_window", comparison.DEFAULT_WINDOW, descriptor(
        "window of the CSD and density comparisons [s of stamp time]", _D, 1e-3, 1e9)),
    ("comparison_rate", 1.0, descriptor(
        "comparisons per second of stamp time; 0 = with every frame", _D, 0.0, 1e6)),
)


class AnalysisNode(Node):
    """The analysis node (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare(self, PARAMETERS)
        self.streams = tuple(s for s in self.get_parameter("streams").value if s in STREAMS)

        self.tank: TankGeometry | None = None
        self.tank_source = "none"
        self._tracers: deque[tuple[float, np.ndarray]] = deque(maxlen=TRACER_BUFFER)
        self.counters = {s: _StreamCounters() for s in STREAMS}
        self._last_comparison = -math.inf
        self.comparisons = 0
        self._configure()

        self.pub_metrics = {
            "sim": self.create_publisher(JointState, topics.SIM_METRICS, qos.METRICS_QOS),
            "observed": self.create_publisher(JointState, topics.OBSERVED_METRICS,
                                              qos.METRICS_QOS)}
        self.pub_comparison = self.create_publisher(JointState, topics.COMPARISON,
                                                    qos.METRICS_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        if "sim" in self.streams:
            self.create_subscription(PointCloud2, topics.SIM_AGENTS,
                                     lambda m: self._on_agents("sim", m), qos.SENSOR_QOS)
            self.create_subscription(Image, topics.SIM_TRACER, self._on_tracer, qos.SENSOR_QOS)
        if "observed" in self.streams:
            self.create_subscription(PointCloud2, topics.OBSERVED_AGENTS,
                                     lambda m: self._on_agents("observed", m), qos.SENSOR_QOS)
        self.create_subscription(OccupancyGrid, topics.TANK, self._on_tank, qos.LATCHED_QOS)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.add_post_set_parameters_callback(lambda _: self._configure())

    # -- configuration ----------------------------------------------------------------------
    def _configure(self) -> None:
        get = lambda n: self.get_parameter(n).value
        size = float(get("tank_size"))
        if size > 0:
            self.tank = TankGeometry.walled(size, int(get("tank_cells")))
            self.tank_source = "parameter tank_size"
        radius = float(get("cluster_radius")) or default_cluster_radius(
            self.tank.size if self.tank is not None else 30.0)
        self.statistics = SwarmStatistics(self.tank, n_nearest=int(get("n_nearest")),
                                          m_nearest=int(get("m_nearest")),
                                          cluster_radius=radius, voronoi=bool(get("voronoi")),
                                          voronoi_max_agents=int(get("voronoi_max_agents")))
        self.max_rate = float(get("max_rate"))
        self._said_big = False
        self.comparison_rate = float(get("comparison_rate"))
        window = float(get("comparison_window"))
        self.windows = {s: comparison.MetricsWindow(window) for s in STREAMS}

    def _on_tank(self, msg: OccupancyGrid) -> None:
        if float(self.get_parameter("tank_size").value) > 0:
            return
        try:
            geo = cv.occupancy_to_tank(msg)
            tank = TankGeometry(geo.edge, geo.solid)
        except ValueError as err:
            self.get_logger().error(f"{topics.TANK}: {err}")
            self.tank_source = f"invalid {topics.TANK}: {err}"
            return
        if geo.origin != (0.0, 0.0):
            self.get_logger().warning(f"{topics.TANK} origin {geo.origin} is not (0, 0): "
                                      "positions are taken as tank coordinates")
        self.tank, self.tank_source = tank, topics.TANK
        self._configure()

    # -- frames -----------------------------------------------------------------------------
    def _on_tracer(self, msg: Image) -> None:
        try:
            self._tracers.append((cv.stamp_to_sec(msg.header.stamp), cv.image_to_grid(msg)))
        except ValueError as err:
            self.counters["sim"].last_error = f"tracer: {err}"

    def _tracer_for(self, t: float) -> tuple[np.ndarray | None, float]:
        best = None
        for stamp, field in self._tracers:
            if stamp <= t + 1e-9 and (best is None or stamp >= best[0]):
                best = (stamp, field)
        return (best[1], best[0]) if best is not None else (None, math.nan)

    def _on_agents(self, stream: str, msg: PointCloud2) -> None:
        c = self.counters[stream]
        c.received += 1
        t = cv.stamp_to_sec(msg.header.stamp)
        if self.max_rate > 0 and c.last_stamp <= t < c.last_stamp + 1.0 / self.max_rate - 1e-9:
            c.skipped += 1
            return
        try:
            agents = cv.cloud_to_agents(msg)
        except ValueError as err:
            c.malformed += 1
            c.last_error = str(err)
            return
        tracer, tracer_time = (self._tracer_for(t) if stream == "sim" and self.tank is not None
                               else (None, math.nan))
        if tracer is not None and tracer.shape != self.tank.solid.shape:
            tracer, tracer_time = None, math.nan  # a tracer of another tank (before a reset)
        n = len(agents.positions)
        if self.statistics.voronoi and not self.statistics.voronoi_for(n) and not self._said_big:
            self._said_big = True
            self.get_logger().info(
                f"{stream}: frames of {n} agents, more than voronoi_max_agents = "
                f"{self.statistics.voronoi_max_agents}: the Voronoi variants are skipped (NaN)")
        t0 = time.perf_counter()
        try:
            values, metrics = frame_metrics(self.statistics, agents.positions, tracer,
                                            tracer_time)
        except ValueError as err:
            c.malformed += 1
            c.last_error = str(err)
            return
        c.compute_ms = 1e3 * (time.perf_counter() - t0)
        c.analysed += 1
        c.last_stamp = t
        self.pub_metrics[stream].publish(reports.metrics_to_msg(values, stamp=msg.header.stamp))
        self.windows[stream].add(t, metrics)
        self._maybe_compare(t, msg)

    def _maybe_compare(self, t: float, msg: PointCloud2) -> None:
        if any(self.windows[s].latest is None for s in STREAMS):
            return
        if (self.comparison_rate > 0 and self._last_comparison <= t
                < self._last_comparison + 1.0 / self.comparison_rate - 1e-9):
            return
        values = comparison.compare(self.windows["sim"], self.windows["observed"])
        self.pub_comparison.publish(reports.metrics_to_msg(values, stamp=msg.header.stamp))
        self._last_comparison = t
        self.comparisons += 1

    # -- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        statuses = []
        for stream in self.streams:
            c = self.counters[stream]
            level, message = "OK", f"{c.analysed} frames analysed"
            if c.malformed:
                level, message = "WARN", f"{c.malformed} malformed frames: {c.last_error}"
            elif c.received == 0:
                message = "no frame received yet"
            elif self.tank is None:
                level, message = "WARN", (f"{message}; no tank ({topics.TANK} not received): "
                                          "no tracer ratio or density")
            statuses.append(reports.diagnostic_status(
                f"{self.get_name()}: {stream} metrics", level, message, {
                    "frames_received": c.received, "frames_analysed": c.analysed,
                    "frames_skipped_max_rate": c.skipped, "frames_malformed": c.malformed,
                    "last_stamp": c.last_stamp if math.isfinite(c.last_stamp) else math.nan,
                    "compute_ms": c.compute_ms, "tank": self.tank_source,
                    "cluster_radius": self.statistics.cluster_radius,
                    "comparisons": self.comparisons, "last_error": c.last_error,
                    # matched by this node's publishers (discovery is pairwise)
                    "metrics_subscribers": self.pub_metrics[stream].get_subscription_count(),
                    "comparison_subscribers": self.pub_comparison.get_subscription_count(),
                }, hardware_id="jelly_twin"))
        self.pub_diag.publish(reports.diagnostic_array(statuses, stamp=self.get_clock().now()))


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(AnalysisNode, args, parameters=lambda: PARAMETERS,
                               summary=__doc__.split("\n\n")[0])

if __name__ == "__main__":
    sys.exit(main())
