"""ROS 2 throughput of the twin over real DDS (localhost only, domains 190-199).

1. ``agents_10k``: PointCloud2 agent messages of N = 10000 published at 10 Hz by their own
   process for ``duration`` s; received rate, lost messages and delivery latency (stamp = the
   publisher's wall clock) at a subscriber, and the conversion costs per message.
2. ``latency_1024``: the sim node on grid 2 (90 m, N = 1024) at real time with the analysis
   node: wall time from a sim frame's arrival to the arrival of its metrics (same stamp).
3. ``realtime_1024_grid2``: in the same run, simulated time against wall time on /clock and
   the sim node's own diagnostics (achieved real-time factor, overruns, publish cost).
4. ``twin_at_scale``: the same run with the dashboard too (saving a temporary .rrd), at
   N = 16384 and 131072 in grid 2's density (tank and grid scaled with sqrt(N/1024)), every
   node on its defaults, measured over ``--scale-window`` s (30) after a 10 s warm-up: the
   real-time factor on /clock, agent clouds and metrics per wall second at the probe, the
   dashboard's agent frames logged per wall second (its /diagnostics), the sim node's publish
   cost and achieved real-time factor, the analysis node's compute_ms, each node's CPU seconds
   per wall second, the machine's CPU time by state (niced runs, steal) and the load average;
   issue 22's targets beside them as checks.

    python benchmarks/bench_ros.py [--duration 8]   # prints, writes benchmarks/ros.json
    python benchmarks/bench_ros.py --only twin_at_scale   # one measurement (merged into --out)
    python benchmarks/run_benchmarks.py --only ros   # all of them into results.json's "ros"
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests" / "ros"), str(HERE.parent / "tests")]

from ros_helpers import REPO, DomainIds, NodeProcess, Probe

N_LARGE = 10_000
RATE = 10.0
GRID2 = REPO / "config" / "grid2_sink.yaml"


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def conversion_costs(n: int = N_LARGE, repeats: int = 20) -> dict[str, float]:
    """Milliseconds per message for the numpy <-> message conversions at N agents."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    from jelly_msgs_py import conversions as cv

    rng = np.random.default_rng(0)
    xy, theta, bell = rng.uniform(0, 90, (n, 2)), rng.uniform(-3, 3, n), rng.uniform(0, 6, n)

    def per_call(fn, times: int = repeats) -> float:
        fn()
        t = time.perf_counter()
        for _ in range(times):
            fn()
        return 1e3 * (time.perf_counter() - t) / times

    cloud = cv.agents_to_cloud(xy, theta, bell, stamp=1.0)
    wire = serialize_message(cloud)
    return {
        "agents_to_cloud_ms": per_call(lambda: cv.agents_to_cloud(xy, theta, bell, stamp=1.0)),
        "cloud_to_agents_ms": per_call(lambda: cv.cloud_to_agents(cloud)),
        "serialize_ms": per_call(lambda: serialize_message(cloud)),
        "deserialize_ms": per_call(lambda: deserialize_message(wire, PointCloud2)),
        "posearray_bytes_ms": per_call(lambda: cv.posearray_bytes(xy, theta), 3),
        "message_bytes": len(wire),
    }


PUBLISHER = """
import sys, time
import numpy as np
import rclpy
from sensor_msgs.msg import PointCloud2
from jelly_msgs_py import conversions as cv, qos, topics
n, rate, duration = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node("bench_publisher")
pub = node.create_publisher(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
while pub.get_subscription_count() < 1:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(1.0)
rng = np.random.default_rng(1)
xy = rng.uniform(0, 90, (n, 2)); theta = rng.uniform(-3, 3, n); bell = rng.uniform(0, 6, n)
period, start, k = 1.0 / rate, time.monotonic(), 0
while k < int(duration * rate):
    target = start + k * period
    while time.monotonic() < target:
        time.sleep(min(0.002, max(0.0, target - time.monotonic())))
    xy += 0.01
    pub.publish(cv.agents_to_cloud(xy, theta, bell, ids=None, stamp=time.time()))
    k += 1
print(f"published {k}", flush=True)
time.sleep(0.5)
node.destroy_node(); rclpy.shutdown()
"""


def bench_agents_10k(domain: int, duration: float) -> dict[str, float]:
    import subprocess

    from ros_helpers import ros_env
    from sensor_msgs.msg import PointCloud2

    from jelly_msgs_py import conversions as cv
    from jelly_msgs_py import qos, topics

    with Probe(domain) as probe:
        got = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS,
                            lambda m: (time.time(), cv.stamp_to_sec(m.header.stamp),
                                       cv.cloud_to_agents(m).positions.shape[0]))
        proc = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(N_LARGE), str(RATE),
                                 str(duration)], env=ros_env(domain), cwd=REPO,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            probe.spin_until(lambda: proc.poll() is not None, duration + 40.0)
            probe.spin_for(0.3)
        finally:
            if proc.poll() is None:
                proc.kill()
            out = proc.communicate(timeout=5)[0]
    expected = int(duration * RATE)
    rows = [r for _, r in got]
    latency = [1e3 * (arrive - sent) for arrive, sent, _ in rows]
    span = rows[-1][1] - rows[0][1] if len(rows) > 1 else float("nan")
    return {
        "n_agents": N_LARGE, "rate_hz": RATE, "published": expected,
        "received": len(rows), "lost": expected - len(rows),
        "received_rate_hz": (len(rows) - 1) / span if span > 0 else float("nan"),
        "latency_ms_median": _percentile(latency, 50), "latency_ms_p95": _percentile(latency, 95),
        "latency_ms_max": max(latency) if latency else float("nan"),
        "all_complete": all(n == N_LARGE for _, _, n in rows),
        "publisher_output": out.strip().splitlines()[-1] if out.strip() else "",
    }


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


_CPU_STATES = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")


def _machine_ticks() -> np.ndarray:
    """The machine's CPU ticks so far in each of _CPU_STATES (/proc/stat)."""
    line = Path("/proc/stat").read_text().splitlines()[0].split()
    return np.array([int(x) for x in line[1:1 + len(_CPU_STATES)]], dtype=float)


def twin_window(domain: int, duration: float, overrides: dict | None = None,
                dashboard: bool = False, warmup: float = 1.0, startup: float = 60.0) -> dict:
    """The sim node on grid 2 (``overrides`` as its ROS parameters) at real time with the
    analysis node, with ``dashboard`` the dashboard saving to a temporary .rrd too, each on its
    defaults; what a probe receives in ``duration`` s of wall time after ``warmup`` s: /clock
    (wall, sim), sim frames and metrics (stamp -> arrival), the /diagnostics statuses (arrival,
    name, values), each node's (and the probe's) CPU seconds per wall second and the machine's
    CPU time by state. The clock
    list starts with the last time received before the window."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, PointCloud2
    from std_srvs.srv import SetBool

    from jelly_msgs_py import conversions as cv
    from jelly_msgs_py import qos, reports, topics

    def ns(stamp) -> int:
        return stamp.sec * 10**9 + stamp.nanosec

    sim_args = ["-p", f"config_file:={GRID2}", "-p", "real_time_factor:=1.0",
                "-p", "start_paused:=true"]
    for key, value in (overrides or {}).items():
        sim_args += ["-p", f"{key}:={value}"]
    with contextlib.ExitStack() as stack:
        nodes = {"sim": stack.enter_context(NodeProcess("jelly_sim_node.ros.sim_node", domain,
                                                        sim_args)),
                 "analysis": stack.enter_context(NodeProcess(
                     "jelly_analysis_node.ros.analysis_node", domain,
                     ["-p", "use_sim_time:=true"]))}
        if dashboard:
            rrd = Path(stack.enter_context(tempfile.TemporaryDirectory())) / "twin.rrd"
            nodes["dashboard"] = stack.enter_context(NodeProcess(
                "jelly_analysis_node.ros.dashboard_node", domain, args=["--save", str(rrd)]))
        probe = stack.enter_context(Probe(domain))
        agents = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS,
                               lambda m: ns(m.header.stamp))
        metrics = probe.collect(JointState, topics.SIM_METRICS, qos.METRICS_QOS,
                                lambda m: ns(m.header.stamp))
        clock = probe.collect(Clock, topics.CLOCK, qos.CLOCK_QOS,
                              lambda m: cv.stamp_to_sec(m.clock))
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS,
                             lambda m: [(s.name, reports.diagnostic_values(s))
                                        for s in m.status])
        readers = len(nodes)  # the probe, the analysis node and the dashboard
        ready = probe.spin_until(
            lambda: probe.node.count_subscribers(topics.SIM_AGENTS) >= readers
            and probe.node.count_publishers(topics.SIM_METRICS) >= 1, startup)
        if not ready:
            raise RuntimeError("nodes not up:\n" + "\n".join(p.output() for p in nodes.values()))
        probe.call(SetBool, "/jelly_sim_node/pause", SetBool.Request(data=False))
        # The first steps compile the kernel where the cache has none for this N's path:
        # the warm-up starts once sim time moves, metrics come and the dashboard logs.
        logged = lambda: any(name.startswith("jelly_dashboard: sim")
                             and int(v.get("frames_logged", 0)) > 0 for _, m in diag[-3:]
                             for name, v in m)
        running = probe.spin_until(lambda: clock and clock[-1][1] >= 0.2 and metrics
                                   and (logged() or not dashboard), startup + 600.0)
        if not running:
            raise RuntimeError("the twin does not run:\n"
                               + "\n".join(p.output() for p in nodes.values()))
        probe.spin_for(warmup)  # discovery of late readers, the start's transient
        c0, a0, m0, d0 = len(clock), len(agents), len(metrics), len(diag)
        pids = {**{k: p.proc.pid for k, p in nodes.items()}, "probe": os.getpid()}
        cpu0 = {k: _cpu_seconds(pid) for k, pid in pids.items()}
        ticks = _machine_ticks()
        w0 = time.monotonic()
        probe.spin_for(duration)
        wall = time.monotonic() - w0
        dead = [k for k, p in nodes.items() if not p.alive()]
        if dead:
            raise RuntimeError(f"{', '.join(dead)} node died:\n"
                               + "\n".join(nodes[k].output() for k in dead))
        cpu = {k: (_cpu_seconds(pid) - cpu0[k]) / wall for k, pid in pids.items()}
        ticks = _machine_ticks() - ticks
    return {"clock": clock[c0 - 1:], "frames": {s: t for t, s in agents[a0:]},
            "metrics": {s: t for t, s in metrics[m0:]},
            "statuses": [(t, name, v) for t, m in diag[d0:] for name, v in m],
            "wall_s": wall, "cpu_per_wall_s": cpu,
            # where the machine's cores went meanwhile: niced runs ("nice") share them, and
            # "steal" is time the hypervisor gave to other guests
            "machine_cpu_shares": {k: round(float(v), 3) for k, v in
                                   zip(_CPU_STATES, ticks / max(ticks.sum(), 1.0))}}


def _values(window: dict, prefix: str, key: str) -> list[float]:
    """``key`` of every status in the window whose name starts with ``prefix``."""
    return [float(v[key]) for _, name, v in window["statuses"]
            if name.startswith(prefix) and key in v]


def _rate(window: dict, prefix: str, key: str) -> float:
    """Growth per wall second of a counter ``key`` of the statuses named ``prefix``."""
    rows = [(t, float(v[key])) for t, name, v in window["statuses"]
            if name.startswith(prefix) and key in v]
    if len(rows) < 2 or rows[-1][0] <= rows[0][0]:
        return float("nan")
    return (rows[-1][1] - rows[0][1]) / (rows[-1][0] - rows[0][0])


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def sim_figures(window: dict) -> dict:
    """Simulated time over wall time on /clock (arrivals from the last time before the window
    to the last in it), and the sim node's own diagnostics."""
    clock = window["clock"]
    wall = clock[-1][0] - clock[0][0]
    achieved = _values(window, "jelly_sim_node", "achieved_real_time_factor")
    overruns = _values(window, "jelly_sim_node", "overruns")
    return {
        "wall_s": wall, "sim_s": clock[-1][1] - clock[0][1],
        "real_time_factor": (clock[-1][1] - clock[0][1]) / wall,
        "node_achieved_rtf_min": min(achieved) if achieved else float("nan"),
        "node_achieved_rtf_mean": statistics.fmean(achieved) if achieved else float("nan"),
        "overruns": int(overruns[-1]) if overruns else -1,
        "publish_cost_ms": _median(_values(window, "jelly_sim_node", "publish_cost_ms")),
        "steps_per_wall_s": _rate(window, "jelly_sim_node", "steps"),
        "agent_frames_hz": len(window["frames"]) / window["wall_s"],
    }


def bench_sim_with_analysis(domain: int, duration: float) -> tuple[dict, dict]:
    window = twin_window(domain, duration)
    frames, done = window["frames"], window["metrics"]
    lat = [1e3 * (done[s] - frames[s]) for s in frames if s in done]
    latency = {
        "n_agents": 1024, "frames_received": len(frames), "frames_with_metrics": len(lat),
        "latency_ms_median": _percentile(lat, 50), "latency_ms_p95": _percentile(lat, 95),
        "latency_ms_max": max(lat) if lat else float("nan"),
        "analysis_compute_ms": _median(_values(window, "jelly_analysis_node: sim",
                                               "compute_ms")),
    }
    realtime = {"n_agents": 1024, "tank": "grid 2 (90 m, 41 cells)",
                "target_real_time_factor": 1.0, **sim_figures(window)}
    return latency, realtime


#: N of the twin at scale, and issue 22's targets there (real-time factor, clouds and
#: metrics per wall second; None: no target).
SCALE_TARGETS = {16384: (1.0, 10.0, 2.0), 131072: (0.5, None, 1.0)}
SCALE_WINDOW = 30.0
SCALE_WARMUP = 10.0


def bench_twin_at_scale(domains: DomainIds, window_s: float = SCALE_WINDOW) -> dict:
    """Sim, analysis and dashboard nodes on their defaults at grid 2's density, each N of
    SCALE_TARGETS; the machine's load average beside each (other runs share the cores)."""
    from run_benchmarks import fixed_density_overrides

    out = {}
    for n, (rtf, clouds, metrics) in SCALE_TARGETS.items():
        overrides = fixed_density_overrides(n)
        load_before = os.getloadavg()
        w = twin_window(domains.next(), window_s, overrides, dashboard=True,
                        warmup=SCALE_WARMUP, startup=180.0)
        figures = {
            "n_agents": n, "tank_m": round(overrides["tank.size"], 1),
            "tank_cells": overrides["tank.cells"], "warmup_s": SCALE_WARMUP,
            **sim_figures(w),
            "metrics_hz": len(w["metrics"]) / w["wall_s"],
            "analysis_compute_ms": _median(_values(w, "jelly_analysis_node: sim",
                                                   "compute_ms")),
            "dashboard_frames_logged_hz": _rate(w, "jelly_dashboard: sim", "frames_logged"),
            "dashboard_log_ms_mean": (_values(w, "jelly_dashboard: sim", "log_ms_mean")
                                      or [float("nan")])[-1],
            "cpu_per_wall_s": {k: round(v, 2) for k, v in w["cpu_per_wall_s"].items()},
            "machine_cpu_shares": w["machine_cpu_shares"],
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in os.getloadavg()],
            "target_real_time_factor": rtf, "target_clouds_hz": clouds,
            "target_metrics_hz": metrics,
        }
        out[str(n)] = figures
    return out


def scale_checks(scale: dict) -> dict[str, bool]:
    """Issue 22's targets against the measured figures (5 % slack on the rates)."""
    checks = {}
    for key, f in scale.items():
        checks[f"twin_{key}_real_time_factor"] = \
            f["real_time_factor"] >= 0.95 * f["target_real_time_factor"]
        if f["target_clouds_hz"] is not None:
            checks[f"twin_{key}_clouds_hz"] = f["agent_frames_hz"] >= 0.95 * f["target_clouds_hz"]
        checks[f"twin_{key}_metrics_hz"] = f["metrics_hz"] >= f["target_metrics_hz"]
    return checks


MEASUREMENTS = ("conversions", "agents_10k", "realtime_1024", "twin_at_scale")


def run(duration: float = 8.0, only: tuple[str, ...] = MEASUREMENTS,
        scale_window: float = SCALE_WINDOW) -> dict:
    domains = DomainIds("bench_ros")
    results, checks = {}, {}
    if "conversions" in only:
        results["conversions_10k"] = conversion_costs()
    if "agents_10k" in only:
        a = results["agents_10k"] = bench_agents_10k(domains.next(), duration)
        checks["agents_10k_keeps_up"] = a["lost"] <= 0.05 * a["published"] \
            and a["received_rate_hz"] > 0.95 * RATE and a["latency_ms_p95"] < 100.0
    if "realtime_1024" in only:
        lat, rt = bench_sim_with_analysis(domains.next(), duration)
        results["latency_1024"], results["realtime_1024_grid2"] = lat, rt
        checks["latency_1024_under_100ms"] = lat["latency_ms_p95"] < 100.0
        checks["realtime_1024_grid2"] = rt["real_time_factor"] > 0.95 and rt["overruns"] == 0
    if "twin_at_scale" in only:
        results["twin_at_scale"] = bench_twin_at_scale(domains, scale_window)
        checks.update(scale_checks(results["twin_at_scale"]))
    results["checks"] = checks
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=8.0, help="seconds per measurement")
    parser.add_argument("--only", nargs="+", choices=MEASUREMENTS, default=MEASUREMENTS,
                        help="measurements to run (default all)")
    parser.add_argument("--scale-window", type=float, default=SCALE_WINDOW,
                        help="seconds of wall time measured per N of twin_at_scale (>= 20)")
    parser.add_argument("--out", default=str(HERE / "ros.json"))
    args = parser.parse_args()
    if args.scale_window < 20.0:
        parser.error(f"--scale-window {args.scale_window:g}: at least 20 s")
    results = run(args.duration, tuple(args.only), args.scale_window)
    print(json.dumps(results, indent=2))
    out = Path(args.out)
    if set(args.only) != set(MEASUREMENTS) and out.exists():  # the others keep their figures
        old = json.loads(out.read_text())
        results = {**old, **results, "checks": {**old.get("checks", {}), **results["checks"]}}
    out.write_text(json.dumps(results, indent=2) + "\n")
    return 0 if all(results["checks"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
