"""jelly-sim-node over real DDS: message content against an in-process replica, grid geometry,
/clock rate and real-time factor, parameter descriptors and rejection, live and structural
updates, services."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterType
from ros_helpers import REPO, DomainIds, NodeProcess, Probe
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, PointCloud2, PointField
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_sim_node import params
from jelly_sim_node.physics import model
from jelly_sim_node.simulation import Simulation

DOMAINS = DomainIds("test_ros_sim_node")
NODE = "jelly_sim_node"
PARAMS_FILE = REPO / "config" / "jelly_sim_node.yaml"
STARTUP = 30.0  # [s] bound on start-up plus discovery (numba cache loads, 2 shared cores)


@pytest.fixture(scope="module")
def twin():
    """One sim node at real time on the grid-1 params file, and a probe listening to it."""
    domain = DOMAINS.next()
    with NodeProcess("jelly_sim_node.ros.sim_node", domain,
                     ["--params-file", str(PARAMS_FILE), "-p", "real_time_factor:=1.0"]) as proc, \
            Probe(domain) as probe:
        streams = {
            "clock": probe.collect(Clock, topics.CLOCK, qos.CLOCK_QOS,
                                   lambda m: cv.stamp_to_sec(m.clock)),
            "agents": probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS),
            "poses": probe.collect(PoseArray, topics.SIM_POSES, qos.SENSOR_QOS),
            "tracer": probe.collect(Image, topics.SIM_TRACER, qos.SENSOR_QOS),
            "flow": probe.collect(Image, topics.SIM_FLOW, qos.SENSOR_QOS),
            "tank": probe.collect(OccupancyGrid, topics.TANK, qos.LATCHED_QOS),
        }
        ok = probe.spin_until(lambda: len(streams["agents"]) >= 5 and streams["tank"]
                              and len(streams["tracer"]) >= 2, STARTUP)
        assert ok, f"no data from the sim node:\n{proc.output()}"
        yield proc, probe, streams


def stamp(msg) -> float:
    return cv.stamp_to_sec(msg.header.stamp)


def xyz_points(msg: PointCloud2) -> np.ndarray:
    """The points of a cloud by the rule of point-cloud viewers: FLOAT32 fields named x, y
    and z (KeyError if one is missing), whatever else the cloud holds."""
    fields = {f.name: f for f in msg.fields}
    assert all(fields[c].datatype == PointField.FLOAT32 for c in "xyz")
    dt = np.dtype({"names": list("xyz"), "formats": ["<f4"] * 3,
                   "offsets": [fields[c].offset for c in "xyz"], "itemsize": msg.point_step})
    return np.frombuffer(bytes(msg.data), dtype=dt)


def test_agents_and_poses_round_trip_exactly_against_a_replica(twin):
    _, _, streams = twin
    cloud = streams["agents"][1][1]
    t = stamp(cloud)
    steps = round(t / 0.01)
    assert abs(steps * 0.01 - t) < 1e-9 and steps % 10 == 0  # on a 10 Hz sim-time boundary
    replica = Simulation(params.load_config(PARAMS_FILE))
    replica.advance(steps)
    s = replica.state
    got = cv.cloud_to_array(cloud)
    assert cloud.width == 256 and cloud.header.frame_id == topics.TANK_FRAME
    np.testing.assert_array_equal(got["x"], s[model.X].astype(np.float32))
    np.testing.assert_array_equal(got["y"], s[model.Y].astype(np.float32))
    wrapped = np.pi - np.mod(np.pi - s[model.THETA], 2 * np.pi)
    np.testing.assert_array_equal(got["theta"], wrapped.astype(np.float32))
    np.testing.assert_array_equal(got["bell_phase"],
                                  np.mod(s[model.BELL], 2 * np.pi).astype(np.float32))
    np.testing.assert_array_equal(got["id"], np.arange(256))
    xyz = xyz_points(cloud)  # as RViz2's XYZ transformer and rerun's import read a cloud
    np.testing.assert_array_equal(xyz["x"], s[model.X].astype(np.float32))
    np.testing.assert_array_equal(xyz["y"], s[model.Y].astype(np.float32))
    assert (xyz["z"] == 0).all()
    poses = {stamp(m): m for _, m in streams["poses"]}
    assert t in poses
    p = cv.posearray_to_agents(poses[t])
    np.testing.assert_array_equal(p.positions, s[model.X:model.Y + 1].T)  # float64: exact
    np.testing.assert_allclose(np.cos(p.theta - s[model.THETA]), 1.0, atol=1e-12)


def test_grids_carry_the_tank_geometry_and_sim_time_stamps(twin):
    _, _, streams = twin
    tank = cv.occupancy_to_tank(streams["tank"][0][1])
    assert tank.solid.shape == (41, 41) and tank.origin == (0.0, 0.0)
    assert tank.dx == float(np.float32(30.0 / 41))
    ring = np.zeros((41, 41), bool)
    ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
    np.testing.assert_array_equal(tank.solid, ring)
    tracer_msgs = [m for _, m in streams["tracer"]]
    for m in tracer_msgs:
        assert (m.height, m.width, m.encoding) == (41, 41, "32FC1")
        assert math.isclose(stamp(m) / 0.5, round(stamp(m) / 0.5), abs_tol=1e-9)  # 2 Hz
    tracer = cv.image_to_grid(tracer_msgs[-1], require_finite=True)
    assert tracer[ring].max() == 0.0 and tracer[~ring].sum() > 0  # bells deposit in fluid
    u, v = cv.image_to_flow(streams["flow"][-1][1], require_finite=True)
    assert u.shape == v.shape == (41, 41) and not u.any() and not v.any()  # quiescent
    agent_stamps = np.array([stamp(m) for _, m in streams["agents"]])
    np.testing.assert_allclose(agent_stamps * 10, np.round(agent_stamps * 10), atol=1e-6)


def test_clock_follows_real_time_at_the_clock_rate(twin):
    _, probe, streams = twin
    clock = streams["clock"]
    start = len(clock)
    probe.spin_for(2.0)
    window = clock[start:]
    wall = window[-1][0] - window[0][0]
    sim = window[-1][1] - window[0][1]
    assert len(window) / wall > 40  # 100 Hz nominal; best effort, on a shared machine
    assert 0.85 < sim / wall < 1.15  # real_time_factor 1
    times = [t for _, t in window]
    assert all(b >= a for a, b in itertools.pairwise(times))  # never goes back


def test_every_model_parameter_is_declared_with_unit_and_range(twin):
    _, probe, _ = twin
    names = set(probe.list_parameters(NODE))
    table = params.parameter_table()
    assert set(table) <= names
    assert {"real_time_factor", "publish_rate", "grid_rate", "stop_time"} <= names
    s_phi2, v0, n, kind = probe.describe_parameters(
        NODE, ["signaling.s_phi2", "swimming.v0", "agents.n", "flow.kind"])
    assert s_phi2.type == ParameterType.PARAMETER_DOUBLE and "phi_0" in s_phi2.description
    r = s_phi2.floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 0.5)
    assert "[m/s]" in v0.description and "applies live" in v0.description
    assert n.type == ParameterType.PARAMETER_INTEGER and n.integer_range[0].from_value == 1
    assert "~/reset" in n.description
    assert "none" in kind.additional_constraints and "navier_stokes" in kind.additional_constraints
    assert probe.get_parameters(NODE, ["agents.n", "tracer.c_phi"]) == [256, 0.0083]


@pytest.fixture
def controlled():
    """A fresh sim node, fast, on a smaller swarm, for tests that change it."""
    domain = DOMAINS.next()
    with NodeProcess("jelly_sim_node.ros.sim_node", domain,
                     ["-p", "agents.n:=100", "-p", "real_time_factor:=5.0"]) as proc, \
            Probe(domain) as probe:
        agents = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        clock = probe.collect(Clock, topics.CLOCK, qos.CLOCK_QOS,
                              lambda m: cv.stamp_to_sec(m.clock))
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        assert probe.spin_until(lambda: len(agents) >= 2, STARTUP), proc.output()
        yield probe, agents, clock, diag


def test_invalid_updates_are_rejected_with_the_reason_valid_ones_apply(controlled):
    probe, agents, clock, diag = controlled
    (r,) = probe.set_parameter_dict(NODE, {"signaling.s_phi2": 0.7})
    assert not r.successful and "signaling.s_phi2" in r.reason  # outside the declared range
    (r,) = probe.set_parameter_dict(NODE, {"swimming.v2": 0.0})  # gt 0: the config says so
    assert not r.successful
    assert "swimming.v2 = 0.0" in r.reason and "0 < v2" in r.reason
    (r,) = probe.set_parameter_dict(NODE, {"agents.init_box": 29.9})
    assert not r.successful and "does not fit inside the walls" in r.reason
    (r,) = probe.set_parameter_dict(NODE, {"flow.kind": "vortex"})
    assert not r.successful and "flow.kind" in r.reason
    (r,) = probe.set_parameter_dict(NODE, {"tank.obstacles": "[[1, 2, 3"})
    assert not r.successful and "not valid YAML" in r.reason
    results = probe.set_parameter_dict(NODE, {"signaling.eps_phi0": 0.32,
                                              "repulsion.interaction_radius": 0.2})
    assert [r.successful for r in results] == [True, True]
    assert probe.get_parameters(NODE, ["signaling.eps_phi0"]) == [0.32]
    n = len(agents)
    assert probe.spin_until(lambda: len(agents) > n + 3, 5.0)  # runs on with the new R_i
    (r,) = probe.set_parameter_dict(NODE, {"agents.n": 64})  # structural: at the next reset
    assert r.successful
    assert probe.spin_until(lambda: any(
        "agents.n" in reports.diagnostic_values(m.status[0]).get("pending_reset", "")
        for _, m in diag), 5.0)
    assert agents[-1][1].width == 100
    before = clock[-1][1]
    n = len(agents)
    res = probe.call(Trigger, f"/{NODE}/reset", Trigger.Request())
    assert res.success and "applied agents.n" in res.message, res.message
    assert probe.spin_until(lambda: any(m.width == 64 for _, m in agents[n:]), 10.0)
    first = next(m for _, m in agents[n:] if m.width == 64)
    assert stamp(first) >= before  # the clock continues across episodes


def test_pause_stops_the_clock_and_resume_restarts_it(controlled):
    probe, _, clock, _ = controlled
    res = probe.call(SetBool, f"/{NODE}/pause", SetBool.Request(data=True))
    assert res.success and res.message.startswith("paused")
    probe.spin_for(0.3)
    held = clock[-1][1]
    probe.spin_for(0.6)
    assert clock[-1][1] == held
    res = probe.call(SetBool, f"/{NODE}/pause", SetBool.Request(data=False))
    assert res.success
    assert probe.spin_until(lambda: clock[-1][1] > held + 0.5, 5.0)


def test_reset_from_observed_restarts_the_swarm_at_the_observed_positions(controlled):
    probe, agents, _, _ = controlled
    res = probe.call(Trigger, f"/{NODE}/reset_from_observed", Trigger.Request())
    assert not res.success and "no frame received" in res.message
    rng = np.random.default_rng(3)
    xy = rng.uniform(2.0, 28.0, (30, 2))
    xy[4] = np.nan  # a lost track: skipped
    xy[7] = (0.2, 15.0)  # in the west wall: moved to the nearest fluid cell centre
    theta = np.full(30, np.nan)
    theta[:10] = rng.uniform(-3, 3, 10)
    pub = probe.publisher(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
    assert probe.wait_for_subscribers(pub)
    probe.publish_until([(pub, cv.agents_to_cloud(xy, theta, stamp=12.5))], lambda: False,
                        timeout=1.0, period=0.2)  # a few times: best effort
    # Paused, the new episode's first frame (t = 0, published by the reset) is its only one.
    assert probe.call(SetBool, f"/{NODE}/pause", SetBool.Request(data=True)).success
    n = len(agents)
    res = probe.call(Trigger, f"/{NODE}/reset_from_observed", Trigger.Request())
    assert res.success, res.message
    assert "29 agents" in res.message and "1 lost tracks skipped" in res.message
    assert "1 moved out of walls" in res.message
    assert probe.spin_until(lambda: any(m.width == 29 for _, m in agents[n:]), 10.0)
    first = cv.cloud_to_agents(next(m for _, m in agents[n:] if m.width == 29))
    keep = np.delete(np.arange(30), 4)
    expected = xy[keep].astype(np.float32).astype(np.float64)
    moved = 6  # row 7 of the input is row 6 after the lost track
    dx = 30.0 / 41
    np.testing.assert_array_equal(np.delete(first.positions, moved, 0),
                                  np.delete(expected, moved, 0))
    np.testing.assert_allclose(first.positions[moved], (1.5 * dx, 20.5 * dx), rtol=1e-6)
    assert probe.get_parameters(NODE, ["agents.n"]) == [29]


def test_sync_restarts_from_the_observed_frame_with_headings_from_the_tracks_motion():
    """``sync_period``: the episode restarts from the latest observed frame, each agent
    heading where its track went (the message has no theta) and turning as it turned; each
    sync is an event; unreadable and empty frames are counted and change nothing."""
    domain = DOMAINS.next()
    with NodeProcess("jelly_sim_node.ros.sim_node", domain,
                     ["-p", "agents.n:=100", "-p", "real_time_factor:=1.0",
                      "-p", "sync_period:=30.0", "-p", "start_paused:=true"]) as proc, \
            Probe(domain) as probe:
        agents = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        events = probe.collect(String, topics.TWIN_EVENTS, qos.METRICS_QOS, lambda m: m.data)
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        pub = probe.publisher(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        assert probe.spin_until(lambda: diag, STARTUP), proc.output()  # paused: no frames
        assert probe.wait_for_subscribers(pub)
        rng = np.random.default_rng(5)
        n = 20
        start = rng.uniform(8.0, 22.0, (n, 2))
        heading = rng.uniform(-3.0, 3.0, n)
        turning = rng.uniform(-0.3, 0.3, n)  # [rad/s], within 4 sd of L's law (0.14)
        speed = 0.5  # [m/s]
        frames = []
        for k in range(11):  # a circle arc per animal, 1 s of frames at 10 Hz
            t = 0.1 * k
            angle = heading + turning * t
            xy = start + speed / turning[:, None] * np.column_stack(
                [np.sin(angle) - np.sin(heading), np.cos(heading) - np.cos(angle)])
            frames.append(cv.agents_to_cloud(xy, stamp=t))
        empty = cv.agents_to_cloud(np.full((5, 2), np.nan), stamp=1.0)
        malformed = PointCloud2(width=3, height=1)  # no fields at all
        for msg in frames[:-1]:
            pub.publish(msg)
            probe.spin_for(0.05)
        counted = lambda: any(
            int(reports.diagnostic_values(m.status[0]).get("observed_malformed", 0)) >= 1
            and int(reports.diagnostic_values(m.status[0]).get("observed_empty", 0)) >= 1
            for _, m in diag)
        assert probe.publish_until([(pub, frames[-1]), (pub, malformed), (pub, empty)],
                                   counted, timeout=10.0), proc.output()
        assert proc.alive()
        n_before = len(agents)
        assert probe.call(SetBool, f"/{NODE}/pause", SetBool.Request(data=False)).success
        assert probe.spin_until(lambda: any(m.width == n for _, m in agents[n_before:]),
                                10.0), proc.output()
        first = cv.cloud_to_agents(next(m for _, m in agents[n_before:] if m.width == n))
        np.testing.assert_allclose(first.positions, cv.cloud_to_agents(frames[-1]).positions,
                                   rtol=1e-6)
        chord = heading + turning * 0.5  # the direction of the last second's chord of the arc
        np.testing.assert_allclose(np.angle(np.exp(1j * (first.theta - chord))), 0.0,
                                   atol=1e-4)
        assert probe.spin_until(lambda: any("sync at" in e for _, e in events), 5.0)
        line = next(e for _, e in events if "sync at" in e)
        assert f"{n} agents" in line and f"headings from motion {n}" in line, line
        assert f"turning rates {n}" in line, line
        assert probe.get_parameters(NODE, ["agents.n"]) == [n]


def test_step_advances_exactly_step_count_steps_while_paused():
    domain = DOMAINS.next()
    with NodeProcess("jelly_sim_node.ros.sim_node", domain,
                     ["-p", "agents.n:=50", "-p", "start_paused:=true",
                      "-p", "step_count:=37"]) as proc, Probe(domain) as probe:
        clock = probe.collect(Clock, topics.CLOCK, qos.CLOCK_QOS,
                              lambda m: cv.stamp_to_sec(m.clock))
        assert probe.spin_until(lambda: clock, STARTUP), proc.output()
        assert clock[-1][1] == 0.0  # paused: the clock stands
        for k in (1, 2):
            res = probe.call(Trigger, f"/{NODE}/step", Trigger.Request())
            assert res.success and res.message.startswith("37 steps"), res.message
            assert probe.spin_until(lambda k=k: clock[-1][1] >= 0.37 * k - 1e-9, 5.0)
            probe.spin_for(0.3)
            assert clock[-1][1] == pytest.approx(37 * k * 0.01, abs=1e-9)  # and paused again
        assert probe.call(SetBool, f"/{NODE}/pause", SetBool.Request(data=False)).success
        res = probe.call(Trigger, f"/{NODE}/step", Trigger.Request())
        assert not res.success and "paused" in res.message


def test_an_invalid_params_file_stops_the_node_with_the_reason(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("jelly_sim_node:\n  ros__parameters:\n    agents:\n      init_box: 29.9\n")
    with NodeProcess("jelly_sim_node.ros.sim_node", DOMAINS.next(),
                     ["--params-file", str(bad)]) as proc:
        assert proc.proc.wait(STARTUP) == 2
        assert "does not fit inside the walls" in proc.output()


def test_a_fitted_config_runs_the_twin_of_its_tank():
    """`jelly-sim fit`'s output, config/fit_trex_sunbleak.yaml, is a config_file the node
    runs: the tank and the swarm it publishes are the fitted ones."""
    fitted = params.load_config(REPO / "config" / "fit_trex_sunbleak.yaml")
    domain = DOMAINS.next()
    with NodeProcess("jelly_sim_node.ros.sim_node", domain,
                     ["-p", f"config_file:={REPO / 'config' / 'fit_trex_sunbleak.yaml'}",
                      "-p", "real_time_factor:=0.0"]) as proc, Probe(domain) as probe:
        agents = probe.collect(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        tank = probe.collect(OccupancyGrid, topics.TANK, qos.LATCHED_QOS)
        assert probe.spin_until(lambda: agents and tank, STARTUP), proc.output()
        geometry = cv.occupancy_to_tank(tank[0][1])
        assert geometry.solid.shape == (fitted.tank.cells, fitted.tank.cells)
        assert geometry.size[0] == pytest.approx(fitted.tank.size, rel=1e-6)
        assert cv.cloud_to_agents(agents[-1][1]).positions.shape == (fitted.agents.n, 2)
        assert probe.get_parameters(NODE, ["swimming.v0"]) == [fitted.swimming.v0]
