"""The digital twin of a real tank, started by one command, no launch system.

Six nodes, each its own process, on one fresh ``ROS_DOMAIN_ID`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (nothing leaves this machine):

- ``jelly_bridge_node``: replays the whole-swarm TRex window the package ships
  (``TREX_SWARM`` of :mod:`jelly_analysis_node.data`: ~900 sunbleak in a 3 m tank, its first
  50 s at 10 fps; Walter & Couzin 2021, CC BY 4.0, see its ATTRIBUTION.md), calibrated to the
  twin's coordinates, on the simulation's /clock;
- ``jelly_sim_node``: the twin of that tank, ``config/fit_trex_sunbleak.yaml`` (``jelly-sim
  fit``'s output, shipped as ``jelly_sim_node.data.TREX_SWARM_TWIN``), synchronised from the
  observed frame at ``--sync-at`` (1 s: the first second gives the headings their motion);
- ``jelly_fit_node``: the online calibration of the kinematics over a sliding window, setting
  the sim node's parameters when an estimate leaves its interval;
- ``jelly_forecast_node``: ensemble forecasts (``--members``, 20 s ``--horizon``: the
  recording is 50 s) every ``--forecast-period``, scored when the tank gets there against
  persistence and the uncalibrated twin;
- ``jelly_analysis_node``: the metrics of both streams and their comparison;
- ``jelly_dashboard``: the rerun recording ``OUT/twin.rrd`` (``--viewer URL`` also streams
  to a running viewer).

A monitor node in this process waits until every node listens, starts the simulation, syncs
it, follows /clock to the end of the recording, stops the nodes (SIGINT, bounded waits; the
dashboard last, so the recording is complete), prints a summary (the twin against the tank,
the forecast skill against both baselines) and writes ``OUT/twin.png``. Node logs go to
``OUT/logs/``. It takes about a minute here.

    python -m jelly_sim_node.apps.twin_demo [--out demo_output] [--real-time-factor 1]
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

from jelly_analysis_node.data import TREX_SWARM, TREX_SWARM_TWIN_CALIBRATION
from jelly_msgs_py.processes import local_ros_env, stop_process
from jelly_sim_node.data import TREX_SWARM_TWIN

DOMAIN_RANGE = (210, 230)  # the demo's block of domain ids (tests and benchmarks: 10-209)
RECORDING_END = 49.5  # [s] the bundled window's last frames (0 - 49.9 s)
SUMMARY_METRICS = ("R", "hex", "mean_nearest_distance", "mean_cluster_size", "n_agents")
SUMMARY_COMPARISON = ("R_difference", "hex_difference", "mean_cluster_size_difference",
                      "csd_distance", "density_distance")
#: What the online fit may set: a fish's speed and turning; the bell-pulse estimator reads
#: spurious peaks in the spectra of small subsets of fish.
CALIBRATED_KEYS = ("swimming.v0", "noise.d_theta")
#: The forecast's metrics the summary reports the skill of.
SKILL_METRICS = ("R", "mean_nearest_distance", "mean_cluster_size", "density")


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
        from std_msgs.msg import String

        from jelly_msgs_py import conversions as cv
        from jelly_msgs_py import qos, reports, topics

        self.cv, self.reports, self.topics = cv, reports, topics
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("jelly_twin_demo", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock = 0.0
        self.series: dict[str, list[tuple[float, dict[str, float]]]] = {
            "sim": [], "observed": [], "comparison": [], "forecast": [], "skill": [],
            "fit": []}
        self.events: list[str] = []
        self.latest: dict[str, object] = {}
        self.diagnostics: dict[str, object] = {}
        sub = self.node.create_subscription
        sub(Clock, topics.CLOCK, self._on_clock, qos.CLOCK_QOS)
        for key, topic in (("sim", topics.SIM_METRICS), ("observed", topics.OBSERVED_METRICS),
                           ("comparison", topics.COMPARISON), ("forecast", topics.FORECAST_METRICS),
                           ("skill", topics.FORECAST_SKILL), ("fit", topics.FIT)):
            sub(JointState, topic, lambda m, k=key: self._on_metrics(k, m), qos.METRICS_QOS)
        for key, typ, topic, q in (("sim_agents", PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS),
                                   ("observed_agents", PointCloud2, topics.OBSERVED_AGENTS,
                                    qos.SENSOR_QOS),
                                   ("tracer", Image, topics.SIM_TRACER, qos.SENSOR_QOS),
                                   ("tank", OccupancyGrid, topics.TANK, qos.LATCHED_QOS)):
            sub(typ, topic, lambda m, k=key: self.latest.__setitem__(k, m), q)
        sub(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, qos.DIAGNOSTICS_QOS)
        sub(String, topics.TWIN_EVENTS, lambda m: self.events.append(m.data), qos.METRICS_QOS)

    def _on_clock(self, msg) -> None:
        self.clock = max(self.clock, self.cv.stamp_to_sec(msg.clock))

    def _on_metrics(self, key: str, msg) -> None:
        self.series[key].append((self.cv.stamp_to_sec(msg.header.stamp),
                                 self.reports.msg_to_metrics(msg)))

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
        seen = (count(t.SIM_AGENTS) >= 3 and count(t.OBSERVED_AGENTS) >= 6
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
        return int(self.reports.diagnostic_values(status).get(key, 0))

    def forecasts_settled(self, end: float) -> bool:
        """The forecast worker idle and every forecast valid by ``end`` [s] scored."""
        status = self.diagnostics.get("jelly_forecast_node: forecasts")
        if status is None or self.reports.diagnostic_values(status).get("worker_busy") != "false":
            return False
        due = sum(t <= end for t, _ in self.series["forecast"])
        return len(self.series["skill"]) >= due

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


def summary(monitor: Monitor, wall: float, domain: int) -> str:
    lines = [(f"jelly twin demo: {monitor.clock:.1f} s of the tank twinned in {wall:.1f} s of "
              f"wall time ({monitor.clock / wall:.2f}x real time), ROS_DOMAIN_ID {domain}")]
    for key, label in (("sim", "twin (config/fit_trex_sunbleak.yaml)"),
                       ("observed", "tank (TRex sunbleak, 3 m)")):
        series = monitor.series[key]
        if not series:
            lines.append(f"  {label}: no metrics received")
            continue
        means = {k: _finite_mean([v.get(k, math.nan) for _, v in series])
                 for k in SUMMARY_METRICS}
        lines.append(f"  {label}: {len(series)} frames analysed; mean over the run: "
                     + ", ".join(f"{k} {_fmt(means[k])}" for k in SUMMARY_METRICS))
    lines.append("    tank data: TRex sunbleak recording, Walter & Couzin (2021) eLife "
                 f"10:e64000, CC BY 4.0; see {TREX_SWARM / 'ATTRIBUTION.md'}")
    comp = monitor.series["comparison"]
    if comp:
        means = {k: _finite_mean([v.get(k, math.nan) for _, v in comp])
                 for k in SUMMARY_COMPARISON}
        lines.append(f"  twin vs tank ({len(comp)} comparisons), mean over the run: "
                     + ", ".join(f"{k} {_fmt(means[k])}" for k in SUMMARY_COMPARISON))
    syncs = [e for e in monitor.events if e.startswith("sync")]
    calibrations = [e for e in monitor.events
                    if e.startswith("calibration") and "failed" not in e]
    lines.append(f"  {len(syncs)} sync(s), {len(calibrations)} calibration(s), "
                 f"{len(monitor.series['fit'])} online fit(s) published"
                 + (f"; last: {calibrations[-1]}" if calibrations else ""))
    forecasts, skills = monitor.series["forecast"], monitor.series["skill"]
    due = sum(t <= monitor.clock for t, _ in forecasts)
    lines.append(f"  forecasts: {len(forecasts)} published ({due} valid before the recording "
                 f"ends), {len(skills)} scored")
    if skills:
        from jelly_sim_node.twin.scores import aggregate_skill

        total = aggregate_skill([v for _, v in skills])
        for baseline in ("persistence", "uncalibrated"):
            lines.append(f"    skill against {baseline} (of the mean CRPS): " + ", ".join(
                f"{m} {_fmt(total[f'{m}_skill_{baseline}'])}" for m in SKILL_METRICS))
    if skills:
        lines.append("    skill = 1 - CRPS(twin) / CRPS(baseline): above 0 the twin's forecasts "
                     "came closer to what the tank did than the baseline (persistence: the "
                     "swarm stays as it was; uncalibrated: the paper's jellyfish parameters "
                     "in this tank), 1 is perfect, below 0 the baseline did better.")
    for name, status in sorted(monitor.diagnostics.items()):
        level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
        v = monitor.reports.diagnostic_values(status)
        if name.startswith("jelly_sim_node"):
            lines.append(f"  sim node: episode {v.get('episode')}, syncs {v.get('syncs')}, "
                         f"overruns {v.get('overruns')} (ticks it could not keep real time)")
        if name.startswith("jelly_bridge_node"):
            keys = ("frames", "ids", "gaps", "id_switches", "outside_tank", "in_wall_cells",
                    "frames_published")
            lines.append(f"  bridge QA [{('OK', 'WARN', 'ERROR', 'STALE')[level]}]: "
                         + ", ".join(f"{k} {v.get(k, '?')}" for k in keys))
    return "\n".join(lines)


def snapshot(monitor: Monitor, path: Path, cluster_radius: float) -> Path | None:
    """PNG: the twin and the tank side by side, R_6 over time with the forecasts of it."""
    from jelly_analysis_node.figures.twin import ForecastPoint, TankView, twin_figure

    cv = monitor.cv
    tank_msg = monitor.latest.get("tank")
    sim_msg, obs_msg = monitor.latest.get("sim_agents"), monitor.latest.get("observed_agents")
    if tank_msg is None or sim_msg is None or obs_msg is None:
        return None
    tank = cv.occupancy_to_tank(tank_msg)
    views = {}
    for stream, msg in (("sim", sim_msg), ("observed", obs_msg)):
        a = cv.cloud_to_agents(msg)
        views[stream] = TankView(a.positions, a.theta, cv.stamp_to_sec(msg.header.stamp))
    series = {k: [(t, v["R"]) for t, v in monitor.series[k] if "R" in v]
              for k in ("sim", "observed")}
    forecasts = [ForecastPoint(t, v["R"], v.get("R_lo", v["R"]), v.get("R_hi", v["R"]))
                 for t, v in monitor.series["forecast"] if "R" in v]
    twin_figure(path, tank.solid, tank.edge, cluster_radius, views, series, forecasts,
                title="jelly twin of the TRex sunbleak tank (3 m, ~900 fish)")
    return path


def demo_cluster_radius() -> float:
    """R_c of the tank's swarm: the fit's rule on the bundled recording."""
    from jelly_analysis_node.tracking import load_tracks
    from jelly_sim_node.params import load_config
    from jelly_sim_node.twin.fit.pipeline import cluster_radius

    tracks = load_tracks(TREX_SWARM, calibration=TREX_SWARM_TWIN_CALIBRATION)
    return cluster_radius(tracks, load_config(TREX_SWARM_TWIN).tank.size)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jelly-twin-demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="demo_output", help="output folder (default demo_output)")
    p.add_argument("--duration", type=float, default=RECORDING_END,
                   help=f"time of the tank to twin [s] ({RECORDING_END:g}: the recording)")
    p.add_argument("--real-time-factor", type=float, default=1.0,
                   help="tank seconds per wall second (1)")
    p.add_argument("--sync-at", type=float, default=1.0,
                   help="sync the twin from the observed frame at this time [s] (1)")
    p.add_argument("--members", type=int, default=8, help="forecast ensemble members (8)")
    p.add_argument("--horizon", type=float, default=20.0,
                   help="forecast horizon [s] (20: forecasts scored within the recording)")
    p.add_argument("--uncalibrated-members", type=int, default=4,
                   help="members of the uncalibrated twin's ensemble (4)")
    p.add_argument("--forecast-period", type=float, default=10.0,
                   help="tank time between forecasts [s] (10)")
    p.add_argument("--fit-period", type=float, default=20.0,
                   help="tank time between online fits [s] (20)")
    p.add_argument("--domain", type=int, default=None,
                   help=f"ROS_DOMAIN_ID (default: one of {DOMAIN_RANGE[0]}..{DOMAIN_RANGE[1] - 1} "
                        "from the process id)")
    p.add_argument("--viewer", nargs="?", const="", default=None, metavar="URL",
                   help="also stream to a running rerun viewer")
    p.add_argument("--startup-timeout", type=float, default=90.0,
                   help="seconds to wait for every node to listen (90)")
    return p


def start_nodes(opts, domain: int, logs: Path, rrd: Path, radius: float) -> list[Child]:
    dashboard_args = ["--save", str(rrd)]
    if opts.viewer is not None:
        dashboard_args += ["--connect", opts.viewer] if opts.viewer else ["--connect"]
    sim_time = ["-p", "use_sim_time:=true"]
    twin = str(TREX_SWARM_TWIN)
    return [
        Child("dashboard", "jelly_analysis_node.ros.dashboard_node", domain, logs,
              args=dashboard_args, ros_args=["-p", f"cluster_radius:={radius}",
                                             "-p", "max_rate:=2.0"]),
        Child("analysis", "jelly_analysis_node.ros.analysis_node", domain, logs,
              ros_args=[*sim_time, "-p", f"cluster_radius:={radius}",
                        "-p", "voronoi:=false"]),
        Child("bridge", "jelly_analysis_node.ros.bridge_node", domain, logs,
              ros_args=[*sim_time, "-p", f"source:={TREX_SWARM}",
                        "-p", f"calibration_file:={TREX_SWARM_TWIN_CALIBRATION}",
                        "-p", "publish_poses:=false"]),
        Child("fit", "jelly_sim_node.ros.fit_node", domain, logs,
              ros_args=[*sim_time, "-p", f"base_config_file:={twin}",
                        "-p", "auto_calibrate:=true", "-p", "n_bootstrap:=2",
                        "-p", f"fit_period:={opts.fit_period}", "-p", "min_frames:=150",
                        "-p", f"calibrate_keys:={','.join(CALIBRATED_KEYS)}"]),
        Child("forecast", "jelly_sim_node.ros.forecast_node", domain, logs,
              ros_args=[*sim_time, "-p", f"config_file:={twin}",
                        "-p", f"forecast_members:={opts.members}",
                        "-p", f"forecast_horizon:={opts.horizon}",
                        "-p", f"forecast_period:={opts.forecast_period}",
                        "-p", f"uncalibrated_members:={opts.uncalibrated_members}",
                        "-p", "worker_niceness:=0",
                        "-p", f"cluster_radius:={radius}"]),
        Child("sim", "jelly_sim_node.ros.sim_node", domain, logs,
              ros_args=["-p", f"config_file:={twin}",
                        "-p", f"real_time_factor:={opts.real_time_factor}",
                        "-p", f"stop_time:={opts.duration}", "-p", "start_paused:=true",
                        "-p", "publish_poses:=false"]),
    ]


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
    radius = demo_cluster_radius()
    print(f"jelly twin demo: starting 6 nodes on ROS_DOMAIN_ID {domain} (localhost only); "
          f"logs in {logs}", flush=True)
    children: list[Child] = []
    monitor: Monitor | None = None
    failure = ""
    wall = math.nan
    try:
        children = start_nodes(opts, domain, logs, rrd, radius)
        monitor = Monitor(domain)
        if not monitor.spin_until(monitor.listening, opts.startup_timeout, children):
            failure = "the nodes did not come up"
        else:
            from std_srvs.srv import SetBool, Trigger

            t_start = time.monotonic()
            monitor.call(SetBool, "/jelly_sim_node/pause", SetBool.Request(data=False))
            print(f"jelly twin demo: twinning {duration:g} s of the tank at {rtf:g}x real time",
                  flush=True)
            budget = duration / max(rtf, 1e-9) * 3 + 60.0
            if monitor.spin_until(lambda: monitor.clock >= opts.sync_at, budget, children):
                res = monitor.call(Trigger, "/jelly_sim_node/reset_from_observed",
                                   Trigger.Request())
                print(f"jelly twin demo: {res.message}", flush=True)
            if monitor.spin_until(lambda: monitor.clock >= duration - 1e-6, budget, children):
                wall = time.monotonic() - t_start
                monitor.spin_until(lambda: False, 2.0)  # the last frames through the nodes
                monitor.spin_until(lambda: monitor.forecasts_settled(duration), 30.0)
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
        print(summary(monitor, wall, domain))
        written = snapshot(monitor, png, radius)
    finally:
        monitor.close()
    from jelly_analysis_node.viz.rerun_log import read_recording

    entities = sorted(e for e in read_recording(rrd) if not e.startswith("/__"))
    scene = [e for e in entities if e.startswith("/tank")]
    print(f"  wrote {rrd} ({len(entities)} entities: {', '.join(scene)}, "
          f"{sum(e.startswith('/metrics') for e in entities)} metric series, "
          f"{sum(e.startswith('/skill') for e in entities)} skill series); "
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
