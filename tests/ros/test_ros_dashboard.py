"""Rerun recordings, read back with rerun's own reader: the batch RrdWriter of a Simulation run
and the live jelly-dashboard node hold the expected entities with the run's values."""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from ros_helpers import NodeProcess, Probe
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool

from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry
from jelly_analysis_node.viz.rerun_log import RrdWriter, read_recording
from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_sim_node.simulation import Simulation

STARTUP = 30.0
SCENE = ("/tank", "/tank/walls", "/tank/outline", "/tank/tracer", "/tank/flow",
         "/tank/sim/agents", "/tank/sim/headings", "/events")


def rows(rec, entity, component):
    """(time ns, value) of the non-static rows of one component."""
    return [(t, c[component]) for t, c in rec[entity] if t is not None and component in c]


def test_batch_recording_holds_the_scene_and_the_metrics(tmp_path, small_config):
    sim = Simulation(small_config)
    frames = []

    class Keep:
        def write(self, frame):
            frames.append(frame)

    path = tmp_path / "run.rrd"
    with RrdWriter(path, sim) as writer:
        sim.run(3.0, writers=[writer, Keep()])
    rec = read_recording(path)
    assert set(SCENE) <= set(rec)
    assert {f"/metrics/{m}/sim" for m in ("R", "hex", "mean_cluster_size", "tracer_ratio")} \
        <= set(rec)
    agents = rows(rec, "/tank/sim/agents", "Points3D:positions")
    assert [t for t, _ in agents] == [round(f.time * 1e9) for f in frames]  # every 0.5 s
    last = np.array(agents[-1][1])
    np.testing.assert_array_equal(last[:, 0], frames[-1].x.astype(np.float32))
    np.testing.assert_array_equal(last[:, 1], frames[-1].y.astype(np.float32))
    stats = SwarmStatistics(TankGeometry.walled(30.0, 41), cluster_radius=0.5)
    want = [stats.compute(np.column_stack([f.x, f.y]), f.tracer).R for f in frames]
    assert [v[0] for _, v in rows(rec, "/metrics/R/sim", "Scalars:scalars")] == want
    (walls,) = [c for _, c in rec["/tank/walls"]]
    rgba = np.array(walls["GridMap:data"], dtype=np.uint8).reshape(41, 41, 4)
    np.testing.assert_array_equal(np.flipud(rgba[..., 3] > 0), sim.grid.solid)  # row 0 = top
    tracer = rows(rec, "/tank/tracer", "GridMap:data")
    level = np.flipud(np.array(tracer[-1][1], dtype=np.uint8).reshape(41, 41))
    np.testing.assert_array_equal(level, np.rint(np.clip(frames[-1].tracer, 0, 1) * 255))
    # walls over the heat map by draw order in one plane: a viewer draws the walls' transparent
    # cells into its depth buffer, so walls lifted above the heat map would hide it
    (heat_map,) = [c for t, c in rec["/tank/tracer"] if "GridMap:translation" in c][:1]
    assert walls["GridMap:translation"][0][2] == heat_map["GridMap:translation"][0][2]
    assert walls["GridMap:draw_order"][0] > heat_map["GridMap:draw_order"][0]


def test_dashboard_node_records_the_live_twin(tmp_path, ros_domain):
    path = tmp_path / "live.rrd"
    with NodeProcess("jelly_sim_node.ros.sim_node", ros_domain,
                     ["-p", "real_time_factor:=2.0", "-p", "stop_time:=4.0",
                      "-p", "start_paused:=true"]), \
            NodeProcess("jelly_analysis_node.ros.dashboard_node", ros_domain,
                        args=["--save", str(path)]) as dash, \
            Probe(ros_domain) as probe:
        sim_agents = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        clock = probe.collect(Clock, topics.CLOCK, qos.CLOCK_QOS,
                              lambda m: cv.stamp_to_sec(m.clock))
        observed = probe.publisher(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        metrics = probe.publisher(JointState, topics.OBSERVED_METRICS, qos.METRICS_QOS)
        comparison = probe.publisher(JointState, topics.COMPARISON, qos.METRICS_QOS)
        forecast = probe.publisher(JointState, topics.FORECAST_METRICS, qos.METRICS_QOS)
        skill = probe.publisher(JointState, topics.FORECAST_SKILL, qos.METRICS_QOS)
        events = probe.publisher(String, topics.TWIN_EVENTS, qos.METRICS_QOS)
        for pub in (observed, metrics, comparison, forecast, skill, events):
            assert probe.wait_for_subscribers(pub, timeout=STARTUP), dash.output()
        assert probe.spin_until(lambda: all(  # the dashboard listens: start the sim
            probe.node.count_subscribers(t) >= n for t, n in (
                (topics.SIM_AGENTS, 2), (topics.SIM_TRACER, 1), (topics.SIM_FLOW, 1))), STARTUP)
        probe.spin_for(1.0)  # both ends of every match (best effort drops samples until then)
        assert probe.call(SetBool, "/jelly_sim_node/pause", SetBool.Request(data=False)).success
        xy = np.array([[5.0, 5.0], [5.2, 5.1], [np.nan, np.nan], [20.0, 22.0]])
        assert probe.publish_until(
            [(observed, cv.agents_to_cloud(xy, stamp=1.0)),
             (metrics, reports.metrics_to_msg({"R": 0.5, "hex": 0.25}, stamp=1.0)),
             (comparison, reports.metrics_to_msg({"R_difference": 0.125}, stamp=1.0)),
             (forecast, reports.metrics_to_msg({"R": 0.75, "R_lo": 0.5, "R_hi": 1.0,
                                           "R_spread": 0.2, "horizon": 2.0}, stamp=3.0)),
             (skill, reports.metrics_to_msg({"R_skill_persistence": 0.25}, stamp=3.0)),
             (events, String(data="forecast scored: a test event"))],
            lambda: clock and clock[-1][1] >= 4.0, timeout=STARTUP, period=0.5)
        probe.spin_for(0.5)
        assert dash.stop() == 0, dash.output()
        log = dash.output()
    rec = read_recording(path)
    assert set(SCENE) <= set(rec), (sorted(rec), log)
    assert {"/tank/observed/agents", "/metrics/R/observed", "/metrics/hex/observed",
            "/comparison/R_difference"} <= set(rec)
    obs = rows(rec, "/tank/observed/agents", "Points3D:positions")
    assert obs[0][0] == 10**9  # the lost track is not drawn:
    np.testing.assert_array_equal(np.array(obs[0][1], np.float32)[:, :2],
                                  xy[[0, 1, 3]].astype(np.float32))
    assert rows(rec, "/comparison/R_difference", "Scalars:scalars")[0] == (10**9, [0.125])
    for entity, value in (("/metrics/R/forecast", 0.75), ("/metrics/R/forecast_lo", 0.5),
                          ("/metrics/R/forecast_hi", 1.0), ("/skill/R_skill_persistence", 0.25)):
        assert rows(rec, entity, "Scalars:scalars")[0] == (3 * 10**9, [value]), entity
    assert not {"/metrics/R_spread/forecast", "/metrics/horizon/forecast"} & set(rec)
    texts = [str(c) for _, c in rec["/events"]]
    assert any("a test event" in t for t in texts), texts
    recorded = dict(rows(rec, "/tank/sim/agents", "Points3D:positions"))
    sent = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for _, m in sim_agents}
    common = sorted(set(recorded) & set(sent))
    assert common, "no sim frame both received by the probe and recorded"
    a = cv.cloud_to_array(sent[common[-1]])
    p = np.array(recorded[common[-1]])
    np.testing.assert_array_equal(p[:, 0], a["x"])
    np.testing.assert_array_equal(p[:, 1], a["y"])


def test_dashboard_diagnostics_count_the_agent_frames_it_logged(tmp_path, ros_domain):
    with NodeProcess("jelly_analysis_node.ros.dashboard_node", ros_domain,
                     args=["--save", str(tmp_path / "count.rrd")]) as dash, \
            Probe(ros_domain) as probe:
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        sim = probe.publisher(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        assert probe.wait_for_subscribers(sim, timeout=STARTUP), dash.output()

        def latest(stream: str) -> dict[str, str]:
            found = [reports.diagnostic_values(s) for _, m in diag for s in m.status
                     if s.name == f"jelly_dashboard: {stream} agents"]
            return found[-1] if found else {}

        rng = np.random.default_rng(3)
        cloud = lambda t, n: cv.agents_to_cloud(rng.uniform(1, 29, (n, 2)), stamp=t)
        # one frame until the dashboard has one (best effort loses samples while matching)
        assert probe.publish_until([(sim, cloud(0.5, 10))],
                                   lambda: int(latest("sim").get("frames_logged", 0)) >= 1,
                                   timeout=STARTUP), dash.output()
        probe.spin_for(1.5)  # a status after the last of those
        before = int(latest("sim")["frames_logged"])
        k = 7
        for i in range(k):
            sim.publish(cloud(1.0 + i, 50 + 10 * i))
            probe.spin_for(0.1)
        bad = PointCloud2(height=1, width=1, point_step=4, row_step=4)  # no fields: unreadable
        sim.publish(bad)
        assert probe.spin_until(lambda: int(latest("sim").get("frames_malformed", 0)) >= 1,
                                10.0), dash.output()
        values = latest("sim")
        assert int(values["frames_logged"]) - before == k
        assert int(values["frames_received"]) == int(values["frames_logged"]) + 1
        assert 0.0 < float(values["log_ms_mean"]) < 1e4
        assert latest("observed")["frames_logged"] == "0"
        recording = [reports.diagnostic_values(s) for _, m in diag for s in m.status
                     if s.name == "jelly_dashboard: recording"][-1]
        assert recording["errors"] == "1" and "sim agents" in recording["last_error"]


def test_many_agents_keep_every_point_and_every_kth_heading(tmp_path):
    from jelly_analysis_node.viz.rerun_log import TwinLogger

    path = tmp_path / "many.rrd"
    logger = TwinLogger.open(save=path, max_headings=500, cluster_radius=0.5)
    rng = np.random.default_rng(2)
    n = 20_000
    xy, theta = rng.uniform(1, 89, (n, 2)), rng.uniform(-np.pi, np.pi, n)
    theta[::7] = np.nan  # unknown headings get no arrow
    logger.log_agents("sim", 1.0, xy, theta, np.arange(n), labels=np.zeros(n, np.int64))
    logger.close()
    rec = read_recording(path)
    (points,) = [v for _, v in rows(rec, "/tank/sim/agents", "Points3D:positions")]
    assert len(points) == n
    (origins,) = [v for _, v in rows(rec, "/tank/sim/headings", "Arrows3D:origins")]
    known = np.flatnonzero(np.isfinite(theta))
    step = -(-known.size // 500)
    np.testing.assert_array_equal(np.array(origins)[:, :2], xy[known[::step]].astype(np.float32))
    assert 250 < len(origins) <= 500
