"""The nodes against bad input over real DDS: integers for float parameters, non-finite and
unknown parameters, ``--help``, a burst of service calls, a calibration the bridge cannot use
and coordinates too large for the wire's float32."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray
from ros_helpers import REPO, NodeProcess, Probe, ros_env
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics

STARTUP = 40.0  # [s] start-up plus discovery on 2 shared cores
SIM, BRIDGE = "jelly_sim_node.ros.sim_node", "jelly_analysis_node.ros.bridge_node"
NODES = {SIM: "real_time_factor: float = 1.0, 0 .. 1e+06",
         "jelly_analysis_node.ros.analysis_node": "comparison_window: float = 60.0",
         BRIDGE: "fps: float = 0.0, 0 .. 1e+06, read-only"}


@pytest.mark.parametrize("module", sorted(NODES))
def test_help_lists_the_parameters_and_exits_without_starting_ros(module, ros_domain):
    result = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                            text=True, timeout=60, env=ros_env(ros_domain), cwd=REPO,
                            check=False)
    assert result.returncode == 0, result.stderr
    assert NODES[module] in result.stdout and "usage:" in result.stdout
    assert "[INFO]" not in result.stdout + result.stderr  # no node was built


def test_an_unknown_model_parameter_stops_the_sim_node_naming_the_nearest(ros_domain):
    with NodeProcess(SIM, ros_domain, ["-p", "signaling.eps_phi:=0.5"]) as proc:
        assert proc.proc.wait(STARTUP) == 2
        out = proc.output()
    assert "unknown parameter 'signaling.eps_phi' (did you mean signaling.eps_phi0" in out
    assert "Traceback" not in out


def test_sim_node_takes_integers_for_floats_refuses_non_finite_values_and_answers_a_burst(
        ros_domain):
    node = "jelly_sim_node"
    with NodeProcess(SIM, ros_domain, ["-p", "real_time_factor:=0", "-p", "stop_time:=5",
                                       "-p", "agents.n:=50", "-p", "swimming.v1:=1"]) as proc, \
            Probe(ros_domain) as probe:
        assert probe.spin_until(lambda: node in probe.node.get_node_names(), STARTUP), \
            proc.output()
        assert probe.get_parameters(node, ["real_time_factor", "stop_time", "swimming.v1"]) \
            == [0.0, 5.0, 1.0]
        results = probe.set_parameter_dict(node, {"real_time_factor": 2, "swimming.v0": 0})
        assert all(r.successful for r in results), [r.reason for r in results]
        for key, value in (("flow.uniform_velocity", [math.nan, 0.0]),
                           ("flow.lid_speed", math.inf), ("swimming.v0", math.inf)):
            (r,) = probe.set_parameter_dict(node, {key: value})
            assert not r.successful and key in r.reason, (key, r.reason)
        assert "finite" in probe.set_parameter_dict(node, {"flow.lid_speed": math.inf})[0].reason

        client = probe.node.create_client(Trigger, f"/{node}/reset",
                                          qos_profile=qos.SERVICE_QOS)
        assert probe.spin_until(client.service_is_ready, STARTUP)
        futures = [client.call_async(Trigger.Request()) for _ in range(50)]
        assert probe.spin_until(lambda: all(f.done() for f in futures), 30.0), \
            f"{sum(f.done() for f in futures)} of 50 calls answered"
        answers = [f.result() for f in futures]
        assert all(a.success and a.message.startswith("episode ") for a in answers)
        assert len({a.message.split(":")[0] for a in answers}) == 50  # 50 new episodes
        assert proc.alive()


def _statuses(diag: list) -> list:
    return [s for _, m in diag for s in m.status]


def test_live_bridge_counts_float32_overflow_and_says_uncalibrated_on_every_status(ros_domain):
    with NodeProcess(BRIDGE, ros_domain, ["-p", "fps:=25"]) as proc, \
            Probe(ros_domain) as probe:
        out = probe.collect(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        poses = probe.publisher(PoseArray, topics.TRACKER_POSES, qos.SENSOR_QOS)
        assert probe.wait_for_subscribers(poses, timeout=STARTUP), proc.output()
        pa = PoseArray(header=cv.make_header(3.0))
        pa.poses = [Pose(), Pose()]
        pa.poses[0].position.x, pa.poses[0].position.y = 1e39, 2.0  # beyond float32
        pa.poses[1].position.x, pa.poses[1].position.y = 4.0, 5.0
        assert probe.publish_until([(poses, pa)], lambda: bool(out))
        a = cv.cloud_to_agents(out[0][1])
        assert np.isnan(a.positions[0]).all() and a.positions[1].tolist() == [4.0, 5.0]
        assert probe.spin_until(lambda: any(
            int(reports.diagnostic_values(s).get("float32_overflow", 0)) >= 1
            for s in _statuses(diag)), 5.0)
        assert probe.spin_until(lambda: len(_statuses(diag)) >= 3, 5.0)
        assert all("uncalibrated" in s.message for s in _statuses(diag))


def test_bridge_publishes_nothing_until_its_calibration_is_valid(tmp_path, ros_domain):
    source = tmp_path / "tracks.csv"
    source.write_text("frame,id,x,y\n" + "".join(f"{k},0,{10 + k},10\n" for k in range(50)))
    cal = tmp_path / "cal.yaml"
    cal.write_text("type: scale_offset\nscael: 0.1\noffset: [0.0, 0.0]\n")  # misspelled
    with NodeProcess(BRIDGE, ros_domain, ["-p", f"source:={source}", "-p", "fps:=10",
                                          "-p", f"calibration_file:={cal}", "-p", "loop:=true",
                                          "-p", "wait_for_subscribers:=1"]) as proc, \
            Probe(ros_domain) as probe:
        out = probe.collect(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        assert probe.spin_until(lambda: len(_statuses(diag)) >= 2, STARTUP), proc.output()
        probe.spin_for(1.0)  # the replay would have started by now
        assert not out
        statuses = _statuses(diag)
        assert all(s.level == b"\x02" and "calibration" in s.message for s in statuses)
        cal.write_text("type: scale_offset\nscale: 0.1\noffset: [0.0, 0.0]\n")
        assert probe.spin_until(lambda: out, 10.0), proc.output()
        x = cv.cloud_to_agents(out[-1][1]).positions[0, 0]
        assert 1.0 <= x <= 6.0  # calibrated: 0.1 m per unit
        assert proc.alive()


def test_sim_node_refuses_a_reset_it_cannot_hold_and_keeps_the_episode(ros_domain):
    node = "jelly_sim_node"
    start = subprocess.run([sys.executable, "-m", SIM, "--ros-args", "-p", "agents.n:=10000000"],
                           capture_output=True, text=True, timeout=120,
                           env=ros_env(ros_domain), cwd=REPO, check=False)
    assert start.returncode == 2 and "Traceback" not in start.stderr, start.stderr
    assert "agents.n = 10000000" in start.stderr and "GiB available" in start.stderr
    with NodeProcess(SIM, ros_domain, ["-p", "agents.n:=50"]) as proc, \
            Probe(ros_domain) as probe:
        assert probe.spin_until(lambda: node in probe.node.get_node_names(), STARTUP), \
            proc.output()
        assert all(r.successful for r in probe.set_parameter_dict(node, {"agents.n": 10**7}))
        refused = probe.call(Trigger, f"/{node}/reset", Trigger.Request(), timeout=STARTUP)
        # 10^7 agents need about 100 GiB (their neighbour list at the tank's density)
        assert not refused.success and "GiB available" in refused.message, refused.message
        assert all(r.successful for r in probe.set_parameter_dict(node, {"agents.n": 50}))
        again = probe.call(Trigger, f"/{node}/reset", Trigger.Request(), timeout=STARTUP)
        assert again.success and "50 agents" in again.message, again.message
        assert proc.alive()


def test_live_bridge_expires_unseen_ids_and_drops_oversized_messages(ros_domain):
    with NodeProcess(BRIDGE, ros_domain, ["-p", "live_id_timeout:=1", "-p", "max_points:=5"]
                     ) as proc, Probe(ros_domain) as probe:
        out = probe.collect(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        points = probe.publisher(PointCloud2, topics.TRACKER_POINTS, qos.SENSOR_QOS)
        assert probe.wait_for_subscribers(points, timeout=STARTUP), proc.output()

        def relayed(stamp: float) -> bool:
            return any(cv.stamp_to_sec(m.header.stamp) == stamp for _, m in out)

        old = cv.agents_to_cloud(np.ones((3, 2)), ids=np.array([1, 2, 3]), stamp=1.0)
        assert probe.publish_until([(points, old)], lambda: relayed(1.0))
        # ten seconds of stamps later, ids 1..3 are unseen for longer than live_id_timeout
        new = cv.agents_to_cloud(np.ones((1, 2)), ids=np.array([4]), stamp=11.0)
        assert probe.publish_until([(points, new)], lambda: relayed(11.0))
        big = cv.agents_to_cloud(np.ones((6, 2)), ids=np.arange(10, 16), stamp=12.0)

        def values() -> dict:
            return reports.diagnostic_values(_statuses(diag)[-1]) if diag else {}

        assert probe.publish_until([(points, big)], lambda: int(values().get(
            "oversized_messages", 0)) >= 1)
        assert not relayed(12.0)  # 6 points > max_points: dropped, not relayed
        v = values()
        assert int(v["ids_expired"]) == 3 and int(v["live_ids"]) == 1, v
        assert "max_points" in v["last_error"] and proc.alive()
