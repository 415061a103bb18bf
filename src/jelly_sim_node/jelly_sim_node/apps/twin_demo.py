"""The digital twin on its embedded defaults, started by one command, no launch system.

Four nodes, each its own process, on one fresh ``ROS_DOMAIN_ID`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (nothing leaves this machine):

- ``jelly_sim_node``: the grid-1 quiescent scenario (30 m tank, 256 agents), at
  ``--real-time-factor`` (5), pausing at ``--duration`` (60 s) of simulated time;
- ``jelly_bridge_node``: replays the TRex recording the package ships (``TREX_DEMO`` of
  :mod:`jelly_analysis_node.data`, the checkout's ``data/trex_demo``: 40 sunbleak,
  Walter & Couzin 2021, CC BY 4.0, see its ATTRIBUTION.md) on the simulation's /clock, every
  4th frame (10 fps), looping; its uncalibrated TRex units are fitted into the 30 m tank
  (uniform scale, 1 m from the walls, image y flipped);
- ``jelly_analysis_node``: the swarm statistics of both streams and their comparison;
- ``jelly_dashboard``: the rerun recording ``OUT/twin.rrd`` (``--viewer URL`` also streams to
  a running viewer).

A monitor node in this process waits until every node listens, starts the simulation, follows
/clock to the end, stops the nodes (SIGINT, bounded waits; the dashboard last, so the
recording is complete), prints a summary of the metrics and writes the snapshot
``OUT/twin.png``. Node logs go to ``OUT/logs/``. It takes well under a minute here.

    python -m jelly_sim_node.apps.twin_demo [--out demo_output] [--duration 60] [--real-time-factor 5]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jelly_analysis_node.data import TREX_DEMO
from jelly_msgs_py.processes import local_ros_env, stop_process

DOMAIN_RANGE = (160, 190)  # the demo's block of domain ids (tests use 110-159, benchmarks 190+)
SUMMARY_METRICS = ("R", "hex", "mean_cluster_size", "cluster_size_p95", "tracer_ratio",
                   "n_agents", "n_missing")
SUMMARY_COMPARISON = ("R_difference", "hex_difference", "mean_cluster_size_difference",
                      "csd_distance", "csd_wasserstein", "density_distance")


class Child:
    """One node process with its log file."""

    def __init__(self, name: str, module: str, domain: int, log_dir: Path,
                 args: Sequence[str] = (), ros_args: Sequence[str] = ()) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self.log = open(self.log_path, "w")  # noqa: SIM115 - open for the process's life
        self.proc = subprocess.Popen([sys.executable, "-m", module, *args, "--ros-args",
                                      *ros_args], env=local_ros_env(domain),
                                     stdout=self.log, stderr=subprocess.STDOUT)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        rc = stop_process(self.proc, timeout)
        self.log.close()
        return rc

    def tail(self, lines: int = 15) -> str:
        if not self.log.closed:  # a failed run reports the log of a child already stopped
            self.log.flush()
        text = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(f"    {line}" for line in text[-lines:])


class Monitor:
    """The demo's own node (in its own rclpy context): collects what the twin publishes."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Image, JointState, PointCloud2

        from jelly_msgs_py import conversions as cv
        from jelly_msgs_py import qos, topics

        self.cv, self.topics = cv, topics
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("jelly_twin_demo", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock = 0.0
        self.series: dict[str, list[tuple[float, dict[str, float]]]] = {
            "sim": [], "observed": [], "comparison": []}
        self.latest: dict[str, object] = {}
        self.diagnostics: dict[str, object] = {}
        sub = self.node.create_subscription
        sub(Clock, topics.CLOCK, self._on_clock, qos.CLOCK_QOS)
        for key, topic in (("sim", topics.SIM_METRICS), ("observed", topics.OBSERVED_METRICS),
                           ("comparison", topics.COMPARISON)):
            sub(JointState, topic, lambda m, k=key: self._on_metrics(k, m), qos.METRICS_QOS)
        for key, typ, topic, q in (("sim_agents", PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS),
                                   ("observed_agents", PointCloud2, topics.OBSERVED_AGENTS,
                                    qos.SENSOR_QOS),
                                   ("tracer", Image, topics.SIM_TRACER, qos.SENSOR_QOS),
                                   ("tank", OccupancyGrid, topics.TANK, qos.LATCHED_QOS)):
            sub(typ, topic, lambda m, k=key: self.latest.__setitem__(k, m), q)
        sub(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, qos.DIAGNOSTICS_QOS)

    def _on_clock(self, msg) -> None:
        self.clock = max(self.clock, self.cv.stamp_to_sec(msg.clock))

    def _on_metrics(self, key: str, msg) -> None:
        self.series[key].append((self.cv.stamp_to_sec(msg.header.stamp),
                                 self.cv.msg_to_metrics(msg)))

    def _on_diagnostics(self, msg) -> None:
        for s in msg.status:
            self.diagnostics[s.name] = s

    def spin_until(self, predicate, timeout: float, children: Sequence[Child] = ()) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            if any(not c.alive() for c in children):
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def listening(self) -> bool:
        """Every node up, and the simulation's and the analysis' publishers matched with all
        their subscribers. Discovery is pairwise: the monitor seeing the dashboard's
        subscription does not mean the simulation hears it, and a stream of a few frames a
        second can be over before the two find each other (under load, seconds later)."""
        count = self.node.count_subscribers
        t = self.topics
        seen = (count(t.SIM_AGENTS) >= 3 and count(t.OBSERVED_AGENTS) >= 4
                and count(t.SIM_TRACER) >= 3 and count(t.SIM_METRICS) >= 2
                and count(t.COMPARISON) >= 2 and self.node.count_publishers(t.OBSERVED_AGENTS) >= 1)
        return seen and all(
            self._matched(status, key) >= need for status, key, need in (
                ("jelly_sim_node: simulation", "agents_subscribers", count(t.SIM_AGENTS)),
                ("jelly_sim_node: simulation", "tracer_subscribers", count(t.SIM_TRACER)),
                ("jelly_analysis_node: sim metrics", "metrics_subscribers", count(t.SIM_METRICS)),
                ("jelly_analysis_node: observed metrics", "metrics_subscribers",
                 count(t.OBSERVED_METRICS)),
                ("jelly_analysis_node: sim metrics", "comparison_subscribers",
                 count(t.COMPARISON))))

    def _matched(self, status_name: str, key: str) -> int:
        """A node's count of matched subscriptions from its latest diagnostics (0 if none)."""
        status = self.diagnostics.get(status_name)
        if status is None:
            return 0
        return int(self.cv.diagnostic_values(status).get(key, 0))

    def call(self, srv_type, name: str, request, timeout: float = 20.0):
        from jelly_msgs_py.spin import call_service

        return call_service(self.node, self.spin_until, srv_type, name, request, timeout)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _finite_mean(values: list[float]) -> float:
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def _fmt(v: float) -> str:
    return "nan" if not math.isfinite(v) else f"{v:.4g}"


def summary(monitor: Monitor, wall: float, duration: float, domain: int) -> str:
    lines = [(f"jelly twin demo: {monitor.clock:.1f} s simulated in {wall:.1f} s of wall "
              f"time ({monitor.clock / wall:.1f}x real time), ROS_DOMAIN_ID {domain}")]
    for key, label in (("sim", "simulation (grid 1, quiescent)"),
                       ("observed", "observed (TRex sunbleak demo, fitted to the tank)")):
        series = monitor.series[key]
        if not series:
            lines.append(f"  {label}: no metrics received")
            continue
        t, last = series[-1]
        late = [v for s, v in series if s >= 0.5 * duration]
        means = {k: _finite_mean([v[k] for v in late]) for k in SUMMARY_METRICS}
        lines.append(f"  {label}: {len(series)} frames analysed; at t = {t:.1f} s: "
                     + ", ".join(f"{k} {_fmt(last[k])}" for k in SUMMARY_METRICS))
        lines.append("    mean over the second half: "
                     + ", ".join(f"{k} {_fmt(means[k])}" for k in SUMMARY_METRICS[:5]))
    lines.append("    observed data: TRex sunbleak recording, Walter & Couzin (2021) eLife "
                 f"10:e64000, CC BY 4.0; subset, see {TREX_DEMO / 'ATTRIBUTION.md'}")
    comp = monitor.series["comparison"]
    if comp:
        t, last = comp[-1]
        lines.append(f"  sim vs observed ({len(comp)} comparisons), at t = {t:.1f} s: "
                     + ", ".join(f"{k} {_fmt(last[k])}" for k in SUMMARY_COMPARISON))
    for name, status in sorted(monitor.diagnostics.items()):
        level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
        if name.startswith("jelly_analysis_node"):
            v = monitor.cv.diagnostic_values(status)
            lines.append(f"  {name}: received {v.get('frames_received')}, analysed "
                         f"{v.get('frames_analysed')}, {v.get('compute_ms', '?')[:5]} ms per "
                         "frame")
        if name.startswith("jelly_bridge_node"):
            v = monitor.cv.diagnostic_values(status)
            keys = ("frames", "ids", "inf_to_nan", "gaps", "id_switches", "outside_tank",
                    "in_wall_cells", "frames_published", "loops")
            lines.append(f"  bridge QA [{('OK', 'WARN', 'ERROR', 'STALE')[level]}]: "
                         + ", ".join(f"{k} {v.get(k, '?')}" for k in keys))
    return "\n".join(lines)


def snapshot(monitor: Monitor, path: Path) -> Path | None:
    """PNG: tracer, walls, simulated agents by cluster, observed agents; metric series."""
    from jelly_analysis_node.figures.canvas import new_figure, save_figure
    from jelly_analysis_node.statistics import cluster_labels, default_cluster_radius
    from jelly_analysis_node.viz.palette import STREAM_COLOURS, as_floats, cluster_colours

    cv = monitor.cv
    tank_msg, tracer_msg = monitor.latest.get("tank"), monitor.latest.get("tracer")
    sim_msg, obs_msg = monitor.latest.get("sim_agents"), monitor.latest.get("observed_agents")
    if tank_msg is None or sim_msg is None:
        return None
    tank = cv.occupancy_to_tank(tank_msg)
    size = tank.edge
    fig = new_figure(13, 6, layout="tight")
    ax, side = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1]})
    extent = (0, size, 0, size)
    if tracer_msg is not None:
        tracer = np.ma.masked_where(tank.solid, cv.image_to_grid(tracer_msg))
        im = ax.imshow(tracer, origin="lower", extent=extent, cmap="viridis", vmin=0,
                       vmax=max(float(tracer.max()), 1e-6))
        fig.colorbar(im, ax=ax, label="tracer phi", shrink=0.8)
    ax.imshow(np.ma.masked_where(~tank.solid, np.ones(tank.solid.shape)), origin="lower",
              extent=extent, cmap="Greys", vmin=0, vmax=1.6)
    sim = cv.cloud_to_agents(sim_msg)
    labels, _ = cluster_labels(sim.positions, default_cluster_radius(size))
    ax.scatter(sim.positions[:, 0], sim.positions[:, 1], s=9,
               c=as_floats(cluster_colours(labels)), edgecolors="black",
               linewidths=0.3, label=f"simulated ({len(sim.ids)})")
    tick = 0.015 * size
    ax.quiver(sim.positions[:, 0], sim.positions[:, 1], np.cos(sim.theta) * tick,
              np.sin(sim.theta) * tick, angles="xy", scale_units="xy", scale=1, width=0.002)
    if obs_msg is not None:
        obs = cv.cloud_to_agents(obs_msg)
        ok = np.isfinite(obs.positions).all(axis=1)
        ax.scatter(obs.positions[ok, 0], obs.positions[ok, 1], s=28, marker="x",
                   c=[as_floats(STREAM_COLOURS["observed"])], linewidths=1.2,
                   label=f"observed ({int(ok.sum())})")
    ax.set(xlim=(0, size), ylim=(0, size), xlabel="x [m]", ylabel="y [m]", aspect="equal",
           title=f"jelly twin at t = {cv.stamp_to_sec(sim_msg.header.stamp):.1f} s")
    ax.legend(loc="upper right", fontsize=8)
    twin = side.twinx()
    for key in ("sim", "observed"):
        color = as_floats(STREAM_COLOURS[key])
        s = monitor.series[key]
        if s:
            t = [a for a, _ in s]
            side.plot(t, [v["R"] for _, v in s], color=color, label=f"R_6 {key} [m]")
            twin.plot(t, [v["mean_cluster_size"] for _, v in s], color=color, ls="--",
                      label=f"<K> {key}")
    side.set(xlabel="sim time [s]", ylabel="R_6 [m]", title="metrics (solid R, dashed <K>)")
    twin.set_ylabel("mean cluster size <K>")
    side.legend(loc="upper left", fontsize=8)
    twin.legend(loc="upper right", fontsize=8)
    return save_figure(fig, path, dpi=110)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jelly-twin-demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="demo_output", help="output folder (default demo_output)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated time [s] (60)")
    p.add_argument("--real-time-factor", type=float, default=5.0,
                   help="simulated seconds per wall second (5)")
    p.add_argument("--domain", type=int, default=None,
                   help=f"ROS_DOMAIN_ID (default: one of {DOMAIN_RANGE[0]}..{DOMAIN_RANGE[1] - 1} "
                        "from the process id)")
    p.add_argument("--viewer", nargs="?", const="", default=None, metavar="URL",
                   help="also stream to a running rerun viewer")
    p.add_argument("--source", default=str(TREX_DEMO),
                   help="tracking data the bridge replays (default: the bundled TRex subset)")
    p.add_argument("--startup-timeout", type=float, default=90.0,
                   help="seconds to wait for every node to listen (90)")
    return p


def main(argv: list[str] | None = None) -> int:
    opts = build_parser().parse_args(argv)
    out = Path(opts.out).resolve()
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    rrd, png = out / "twin.rrd", out / "twin.png"
    domain = opts.domain if opts.domain is not None else \
        DOMAIN_RANGE[0] + os.getpid() % (DOMAIN_RANGE[1] - DOMAIN_RANGE[0])
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the monitor, in this process
    os.environ["ROS_STATIC_PEERS"] = ""
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    duration, rtf = float(opts.duration), float(opts.real_time_factor)
    print(f"jelly twin demo: starting 4 nodes on ROS_DOMAIN_ID {domain} (localhost only); "
          f"logs in {logs}", flush=True)

    dashboard_args = ["--save", str(rrd)]
    if opts.viewer is not None:
        dashboard_args += ["--connect", opts.viewer] if opts.viewer else ["--connect"]
    children: list[Child] = []
    monitor: Monitor | None = None
    failure = ""
    wall = math.nan
    try:
        children.append(Child("dashboard", "jelly_analysis_node.ros.dashboard_node", domain, logs,
                              args=dashboard_args))
        children.append(Child("analysis", "jelly_analysis_node.ros.analysis_node", domain, logs,
                              ros_args=["-p", "use_sim_time:=true"]))
        children.append(Child("bridge", "jelly_analysis_node.ros.bridge_node", domain, logs,
                              ros_args=["-p", f"source:={opts.source}", "-p", "use_sim_time:=true",
                                        "-p", "fit_tank_size:=30.0", "-p", "fit_margin:=1.0",
                                        "-p", "frame_step:=4", "-p", "loop:=true"]))
        children.append(Child("sim", "jelly_sim_node.ros.sim_node", domain, logs,
                              ros_args=["-p", f"real_time_factor:={rtf}",
                                        "-p", f"stop_time:={duration}",
                                        "-p", "start_paused:=true"]))
        monitor = Monitor(domain)
        if not monitor.spin_until(monitor.listening, opts.startup_timeout, children):
            failure = "the nodes did not come up"
        else:
            from std_srvs.srv import SetBool

            t_start = time.monotonic()
            monitor.call(SetBool, "/jelly_sim_node/pause", SetBool.Request(data=False))
            print(f"jelly twin demo: running {duration:g} s of simulated time at "
                  f"{rtf:g}x real time", flush=True)
            budget = duration / max(rtf, 1e-9) * 3 + 60.0
            if monitor.spin_until(lambda: monitor.clock >= duration - 1e-6, budget, children):
                wall = time.monotonic() - t_start
                monitor.spin_until(lambda: False, 1.5)  # the last frames through the nodes
            else:
                failure = f"simulated time stopped at {monitor.clock:.1f} s"
    except (TimeoutError, OSError) as err:
        failure = str(err)
    finally:
        codes = {}  # the dashboard last, so that its recording holds everything
        for c in sorted(children, key=lambda c: c.name == "dashboard"):
            codes[c.name] = c.stop()
    if failure:
        print(f"jelly twin demo: {failure}", file=sys.stderr)
        for c in children:
            print(f"  {c.name} (exit {codes.get(c.name)}):\n{c.tail()}", file=sys.stderr)
        if monitor is not None:
            monitor.close()
        return 1
    try:
        print(summary(monitor, wall, duration, domain))
        written = snapshot(monitor, png)
    finally:
        monitor.close()
    from jelly_analysis_node.viz.rerun_log import read_recording

    entities = sorted(e for e in read_recording(rrd) if not e.startswith("/__"))
    scene = [e for e in entities if e.startswith("/tank")]
    print(f"  wrote {rrd} ({len(entities)} entities: {', '.join(scene)}, "
          f"{sum(e.startswith('/metrics') for e in entities)} metric series, "
          f"{sum(e.startswith('/comparison') for e in entities)} comparison series); "
          f"open it with `rerun {rrd}`")
    if written:
        print(f"  wrote {written}")
    bad = {k: v for k, v in codes.items() if v != 0}
    if bad:
        print(f"  nodes exited with {bad} (see {logs})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
