"""jelly-analysis-node over real DDS: its metrics equal the statistics library on the same
frame (synthetic frames and the live sim node), the observed stream, the comparison, and
malformed input counted without a crash."""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from ros_helpers import NodeProcess, Probe
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField

from jelly_analysis_node import comparison
from jelly_analysis_node.ros.analysis_node import METRIC_NAMES
from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry
from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics

STARTUP = 30.0
TANK = TankGeometry.walled(30.0, 41)


def stamp(msg) -> float:
    return cv.stamp_to_sec(msg.header.stamp)


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def expected_metrics(positions, tracer=None, tracer_time=math.nan):
    """What the node must publish: the library on the float32 wire values."""
    stats = SwarmStatistics(TANK, cluster_radius=0.5)
    p = np.asarray(positions, dtype=np.float32).astype(np.float64)
    m = stats.compute(p, None if tracer is None else np.asarray(tracer, dtype=np.float32))
    values = m.scalars()
    values["mean_nearest_distance"] = m.mean_nearest_distance
    values["tracer_time"] = tracer_time if tracer is not None else math.nan
    return values, m


@pytest.fixture
def analysis(ros_domain):
    with NodeProcess("jelly_analysis_node.ros.analysis_node", ros_domain,
                     ["-p", "comparison_rate:=0.0"]) as proc, Probe(ros_domain) as probe:
        yield proc, probe


def test_metrics_equal_the_library_and_comparison_follows(analysis):
    proc, probe = analysis
    sim_m = probe.collect(JointState, topics.SIM_METRICS, qos.METRICS_QOS)
    obs_m = probe.collect(JointState, topics.OBSERVED_METRICS, qos.METRICS_QOS)
    comp = probe.collect(JointState, topics.COMPARISON, qos.METRICS_QOS)
    diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
    pubs = {name: probe.publisher(t, topic, q) for name, t, topic, q in (
        ("tank", OccupancyGrid, topics.TANK, qos.LATCHED_QOS),
        ("tracer", Image, topics.SIM_TRACER, qos.SENSOR_QOS),
        ("sim", PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS),
        ("observed", PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS))}
    for pub in pubs.values():
        assert probe.wait_for_subscribers(pub, timeout=STARTUP), proc.output()
    pubs["tank"].publish(cv.tank_to_occupancy(TANK.solid, TANK.dx))
    assert probe.spin_until(lambda: any(
        reports.diagnostic_values(s).get("tank") == topics.TANK for _, m in diag for s in m.status),
        5.0), proc.output()

    rng = np.random.default_rng(7)
    sim_xy = rng.uniform(1.0, 29.0, (200, 2))
    sim_xy[:40] = rng.normal(10.0, 0.4, (40, 2))  # a cluster
    tracer = np.where(TANK.solid, 0.0, rng.uniform(0.0, 0.2, (41, 41)))
    obs_xy = rng.uniform(5.0, 25.0, (40, 2))
    obs_xy[[3, 11]] = np.nan  # lost tracks
    frames = [(pubs["tracer"], cv.grid_to_image(tracer, stamp=1.0)),
              (pubs["sim"], cv.agents_to_cloud(sim_xy, np.zeros(200), np.zeros(200),
                                               stamp=1.25)),
              (pubs["observed"], cv.agents_to_cloud(obs_xy, stamp=1.5))]
    with_tracer = lambda: [m for _, m in sim_m if reports.msg_to_metrics(m)["tracer_time"] == 1.0]
    assert probe.publish_until(frames, lambda: with_tracer() and obs_m and comp), proc.output()

    got = reports.msg_to_metrics(with_tracer()[0])
    assert tuple(got) == METRIC_NAMES and stamp(with_tracer()[0]) == 1.25
    want, m_sim = expected_metrics(sim_xy, tracer, 1.0)
    assert {k: (got[k], want[k]) for k in METRIC_NAMES if not same(got[k], want[k])} == {}
    assert got["tracer_ratio"] > 0 and got["mean_cluster_size"] > 1

    got = reports.msg_to_metrics(obs_m[0][1])
    want, m_obs = expected_metrics(obs_xy)
    assert {k: (got[k], want[k]) for k in METRIC_NAMES if not same(got[k], want[k])} == {}
    assert got["n_missing"] == 2 and math.isnan(got["tracer_ratio"])

    sim_w, obs_w = comparison.MetricsWindow(), comparison.MetricsWindow()
    sim_w.add(1.25, m_sim)
    obs_w.add(1.5, m_obs)
    want = comparison.compare(sim_w, obs_w)
    got = reports.msg_to_metrics(comp[-1][1])
    assert got["window_frames_sim"] >= 1 and got["window_frames_observed"] >= 1
    for name in ("window_frames_sim", "window_frames_observed"):  # repeats of the same frame
        del want[name], got[name]
    assert set(got) | {"window_frames_sim", "window_frames_observed"} == \
        set(comparison.COMPARISON_SERIES)
    assert {k: (got[k], want[k]) for k in want if not same(got[k], want[k])} == {}
    assert got["time_offset"] == -0.25 and 0 < got["density_distance"] <= 1


def test_malformed_frames_are_counted_and_the_node_carries_on(analysis):
    proc, probe = analysis
    sim_m = probe.collect(JointState, topics.SIM_METRICS, qos.METRICS_QOS)
    diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
    pub = probe.publisher(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
    assert probe.wait_for_subscribers(pub, timeout=STARTUP), proc.output()
    bad = PointCloud2(height=1, width=3, point_step=4, row_step=12, is_dense=True)
    bad.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1)]
    bad.data = bytes(12)
    good = cv.agents_to_cloud(np.array([[5.0, 5.0], [6.0, 5.0], [20.0, 20.0]]), stamp=2.0)

    def malformed():
        for _, m in diag:
            for s in m.status:
                v = reports.diagnostic_values(s)
                if s.name.endswith("sim metrics") and int(v.get("frames_malformed", 0)) >= 1:
                    return "no field 'y'" in s.message
        return False

    # Both frames again until both are seen: a best-effort sample can be lost (the bad one
    # alone was, once, under a loaded test run), and diagnostics come at 1 Hz.
    assert probe.publish_until([(pub, bad), (pub, good)], lambda: sim_m and malformed(),
                               timeout=20.0), proc.output()
    assert reports.msg_to_metrics(sim_m[0][1])["n_agents"] == 3
    assert proc.alive()


def test_metrics_of_the_running_sim_equal_the_library_on_the_same_frame(ros_domain):
    with NodeProcess("jelly_sim_node.ros.sim_node", ros_domain, ["-p", "real_time_factor:=2.0"]), \
            NodeProcess("jelly_analysis_node.ros.analysis_node", ros_domain,
                        ["-p", "use_sim_time:=true"]) as proc, Probe(ros_domain) as probe:
        agents = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        tracers = probe.collect(Image, topics.SIM_TRACER, qos.SENSOR_QOS)
        metrics = probe.collect(JointState, topics.SIM_METRICS, qos.METRICS_QOS)

        def matched():
            a = {stamp(m): m for _, m in agents}
            tr = {stamp(m): m for _, m in tracers}
            for _, m in metrics:
                v = reports.msg_to_metrics(m)
                if stamp(m) in a and v["tracer_time"] in tr and v["tracer_time"] > 0:
                    return m, a[stamp(m)], tr[v["tracer_time"]]
            return None

        assert probe.spin_until(lambda: matched() is not None, STARTUP), proc.output()
        m, cloud, tracer_msg = matched()
        got = reports.msg_to_metrics(m)
        want, _ = expected_metrics(cv.cloud_to_agents(cloud).positions,
                                   cv.image_to_grid(tracer_msg), stamp(tracer_msg))
        assert {k: (got[k], want[k]) for k in METRIC_NAMES if not same(got[k], want[k])} == {}
        assert got["n_agents"] == 256 and got["tracer_ratio"] > 0
