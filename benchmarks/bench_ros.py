"""ROS 2 throughput of the twin over real DDS (localhost only, domains 190-199).

1. ``agents_10k``: PointCloud2 agent messages of N = 10000 published at 10 Hz by their own
   process for ``duration`` s; received rate, lost messages and delivery latency (stamp = the
   publisher's wall clock) at a subscriber, and the conversion costs per message.
2. ``latency_1024``: the sim node on grid 2 (90 m, N = 1024) at real time with the analysis
   node: wall time from a sim frame's arrival to the arrival of its metrics (same stamp).
3. ``realtime_1024_grid2``: in the same run, simulated time against wall time on /clock and
   the sim node's own diagnostics (achieved real-time factor, overruns, publish cost).

    python benchmarks/bench_ros.py [--duration 8]   # prints, writes benchmarks/ros.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent / "tests" / "ros"), str(HERE.parent / "tests")]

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


def bench_sim_with_analysis(domain: int, duration: float) -> tuple[dict, dict]:
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, PointCloud2
    from std_srvs.srv import SetBool

    from jelly_msgs_py import conversions as cv
    from jelly_msgs_py import qos, reports, topics

    def ns(stamp) -> int:
        return stamp.sec * 10**9 + stamp.nanosec

    with NodeProcess("jelly_sim_node.ros.sim_node", domain,
                     ["-p", f"config_file:={GRID2}", "-p", "real_time_factor:=1.0",
                      "-p", "start_paused:=true"]) as sim, \
            NodeProcess("jelly_analysis_node.ros.analysis_node", domain,
                        ["-p", "use_sim_time:=true"]) as analysis, Probe(domain) as probe:
        agents = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS,
                               lambda m: ns(m.header.stamp))
        metrics = probe.collect(JointState, topics.SIM_METRICS, qos.METRICS_QOS,
                                lambda m: ns(m.header.stamp))
        clock = probe.collect(Clock, topics.CLOCK, qos.CLOCK_QOS,
                              lambda m: cv.stamp_to_sec(m.clock))
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        ready = probe.spin_until(lambda: probe.node.count_subscribers(topics.SIM_AGENTS) >= 2
                                 and probe.node.count_publishers(topics.SIM_METRICS) >= 1, 60.0)
        if not ready:
            raise RuntimeError(f"nodes not up:\n{sim.output()}\n{analysis.output()}")
        probe.call(SetBool, "/jelly_sim_node/pause", SetBool.Request(data=False))
        probe.spin_for(1.0)  # warm-up (first numba calls, discovery of late readers)
        c0, a0, m0 = len(clock), len(agents), len(metrics)
        probe.spin_for(duration)
        window = clock[c0:]
        frames = {s: t for t, s in agents[a0:]}
        done = {s: t for t, s in metrics[m0:]}
    lat = [1e3 * (done[s] - frames[s]) for s in frames if s in done]
    sim_status = [reports.diagnostic_values(s) for _, m in diag for s in m.status
                  if s.name.startswith("jelly_sim_node")]
    analysis_status = [reports.diagnostic_values(s) for _, m in diag for s in m.status
                       if s.name.startswith("jelly_analysis_node") and "sim" in s.name]
    achieved = [float(v["achieved_real_time_factor"]) for v in sim_status[2:]]
    latency = {
        "n_agents": 1024, "frames_received": len(frames), "frames_with_metrics": len(lat),
        "latency_ms_median": _percentile(lat, 50), "latency_ms_p95": _percentile(lat, 95),
        "latency_ms_max": max(lat) if lat else float("nan"),
        "analysis_compute_ms": float(analysis_status[-1]["compute_ms"]) if analysis_status
        else float("nan"),
    }
    wall = window[-1][0] - window[0][0]
    realtime = {
        "n_agents": 1024, "tank": "grid 2 (90 m, 41 cells)", "target_real_time_factor": 1.0,
        "wall_s": wall, "sim_s": window[-1][1] - window[0][1],
        "real_time_factor": (window[-1][1] - window[0][1]) / wall,
        "node_achieved_rtf_min": min(achieved) if achieved else float("nan"),
        "node_achieved_rtf_mean": statistics.fmean(achieved) if achieved else float("nan"),
        "overruns": int(sim_status[-1]["overruns"]) if sim_status else -1,
        "publish_cost_ms": float(sim_status[-1]["publish_cost_ms"]) if sim_status
        else float("nan"),
        "agent_frames_hz": len(frames) / wall,
    }
    return latency, realtime


def run(duration: float = 8.0) -> dict:
    domains = DomainIds("bench_ros")
    results = {"conversions_10k": conversion_costs()}
    results["agents_10k"] = bench_agents_10k(domains.next(), duration)
    results["latency_1024"], results["realtime_1024_grid2"] = bench_sim_with_analysis(
        domains.next(), duration)
    a, lat, rt = results["agents_10k"], results["latency_1024"], results["realtime_1024_grid2"]
    results["checks"] = {
        "agents_10k_keeps_up": a["lost"] <= 0.05 * a["published"]
        and a["received_rate_hz"] > 0.95 * RATE and a["latency_ms_p95"] < 100.0,
        "latency_1024_under_100ms": lat["latency_ms_p95"] < 100.0,
        "realtime_1024_grid2": rt["real_time_factor"] > 0.95 and rt["overruns"] == 0,
    }
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=8.0, help="seconds per measurement")
    parser.add_argument("--out", default=str(HERE / "ros.json"))
    args = parser.parse_args()
    results = run(args.duration)
    print(json.dumps(results, indent=2))
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    return 0 if all(results["checks"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
