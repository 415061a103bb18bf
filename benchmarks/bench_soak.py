"""Soak of the live bridge under identity churn (domain block 40): a tracker that gives its
animals new ids all the time (as trackers do after occlusions) publishes clouds at 25 Hz for
SOAK_S seconds (600 by default, JELLY_SOAK_S to change it); the bridge's resident memory is
sampled throughout, and its /diagnostics say how many identities it forgot.

    python benchmarks/bench_soak.py        # prints, writes benchmarks/soak.json

A bridge that kept every identity grows without bound here; with `live_id_timeout` (5 s of
stamps) and `max_live_ids` its memory stays flat after the first expiries. `run()` returns
the figures as a dict: RSS at the start, the end and its maximum [MB], the growth over the
second half [MB per minute], messages sent and relayed.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent / "tests" / "ros"), str(HERE.parent / "tests")]

from ros_helpers import DomainIds, NodeProcess, Probe

SOAK_S = float(os.environ.get("JELLY_SOAK_S", "600"))
RATE = 25.0
ANIMALS = 150
NEW_IDS_EVERY = 1.0  # s: every animal gets a fresh id this often
SAMPLE_EVERY = 10.0  # s between memory samples


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def run() -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import PointCloud2

    from jelly_msgs_py import conversions as cv
    from jelly_msgs_py import qos, topics

    domain = DomainIds("bench_soak").next()
    rng = np.random.default_rng(3)
    start = rng.uniform(5.0, 25.0, (ANIMALS, 2))
    with NodeProcess("jelly_analysis_node.ros.bridge_node", domain,
                     ["-p", "tank_size:=30.0"]) as bridge, Probe(domain) as probe:
        relayed = probe.collect(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        diagnostics = probe.collect(DiagnosticArray, "/diagnostics", qos.qos_for("/diagnostics"))
        pub = probe.publisher(PointCloud2, topics.TRACKER_POINTS, qos.SENSOR_QOS)
        probe.wait_for_subscribers(pub, 1, timeout=30.0)
        samples, sent = [], 0
        t0 = time.monotonic()
        next_sample = t0
        while (now := time.monotonic()) - t0 < SOAK_S:
            t = now - t0
            generation = int(t / NEW_IDS_EVERY)
            ids = np.arange(ANIMALS, dtype=np.uint32) + ANIMALS * generation
            xy = start + 0.5 * np.column_stack([np.cos(0.2 * t), np.sin(0.2 * t)])
            pub.publish(cv.agents_to_cloud(xy, ids=ids, stamp=t))
            sent += 1
            if now >= next_sample:
                samples.append((t, _rss_mb(bridge.proc.pid)))
                next_sample += SAMPLE_EVERY
            probe.spin_for(max(0.0, 1.0 / RATE - (time.monotonic() - now)))
        probe.spin_for(2.0)
        alive = bridge.alive()
    times, rss = np.array([s[0] for s in samples]), np.array([s[1] for s in samples])
    late = times >= times[-1] / 2
    growth = float(np.polyfit(times[late] / 60.0, rss[late], 1)[0]) if late.sum() > 2 else np.nan
    forgotten = [kv.value for _, msg in diagnostics for status in msg.status
                 for kv in status.values if kv.key == "ids_expired"]
    return {"soak_s": SOAK_S, "rate_hz": RATE, "animals": ANIMALS,
            "new_ids_every_s": NEW_IDS_EVERY, "identities_sent": ANIMALS * int(SOAK_S),
            "messages_sent": sent, "messages_relayed": len(relayed),
            "rss_start_mb": round(float(rss[0]), 1), "rss_end_mb": round(float(rss[-1]), 1),
            "rss_max_mb": round(float(rss.max()), 1),
            "rss_growth_second_half_mb_per_min": round(growth, 2),
            "expired_reported": forgotten[-1] if forgotten else None,
            "bridge_alive_at_end": alive}


if __name__ == "__main__":
    figures = run()
    (HERE / "soak.json").write_text(json.dumps(figures, indent=1) + "\n")
    print(json.dumps(figures, indent=1))
