"""jelly-fit-node over real DDS: a recording of known truth replayed by the bridge is fitted
window by window, the estimates on /jelly/fit hold the truth, and auto_calibrate sets the
sim node's parameters once, not at every fit; malformed and empty frames, a target without
parameter services, a target that refuses the update and fits that fall due while one runs
are counted on /diagnostics, and no node stops.

Truth: the sim node's base tank (the embedded grid-1 config: 30 m, 41 cells) with 40 agents
at V0 = 0.25 m/s (the base's 0.15) and D_theta = 1 rad^2/s^3 (tau_p = 25 s, the base's 250
s), no tracer coupling, 30 s at 10 fps, 1 cm tracker noise, 2 % of the points lost; written as
a CSV in twin coordinates, which the bridge's identity calibration leaves as they are. The
bridge replays it in real time: the stamps are the fit's clock, and a faster replay
(replay_speed > 1) compresses them, so the animals would seem faster.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from ros_helpers import DomainIds, NodeProcess, Probe
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import String

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

DOMAINS = DomainIds("test_ros_fit_node")
FPS = 10.0
TRUTH = {"agents.n": 40, "swimming.v0": 0.25, "noise.d_theta": 1.0,
         "signaling.eps_phi0": 0.0, "run.dt": frame_step(FPS)}
BASE_V0 = 0.15
CALIBRATED = ("swimming.v0", "noise.d_theta")  # calibrate_keys: the bell pulse is left alone
STARTUP = 30.0  # [s] bound on start-up plus discovery (numba cache loads, 2 shared cores)
FIT = "jelly_sim_node.ros.fit_node"
FIT_NAME = "jelly_fit_node: online fit"


@pytest.fixture(scope="module")
def recording():
    """(the recording in twin coordinates, the wall cell dx, the inner tank size L)."""
    cfg = load_config(overrides=TRUTH)
    tracks = tracked(simulate_tracks(cfg, FPS, 30.0, seed=1), noise=0.01, missing=0.02,
                     swaps=0, seed=2)
    dx = cfg.tank.size / cfg.tank.cells
    return tracks, dx, cfg.tank.size - 2 * dx


def statuses(diagnostics: list, name: str) -> list[dict[str, str]]:
    return [reports.diagnostic_values(s) for _, m in diagnostics for s in m.status if s.name == name]


def latest(diagnostics: list, name: str) -> dict[str, str]:
    found = statuses(diagnostics, name)
    return found[-1] if found else {}


@pytest.fixture(scope="module")
def calibrated(recording, tmp_path_factory):
    """The sim node (paused, on its base config), the fit node (auto_calibrate of V0 and
    D_theta, 15 s windows every 5 s) and the bridge replaying the recording, to the end of
    the replay and of the fits; then the sim node's V0 and Omega read back."""
    tracks, _, _ = recording
    tmp = tmp_path_factory.mktemp("fit_node")
    csv, cal = tmp / "tracks.csv", tmp / "identity.yaml"
    rows = ["frame,id,x,y"] + [f"{k},{i},{x:.5f},{y:.5f}"
                               for k, frame in enumerate(tracks.positions)
                               for i, (x, y) in enumerate(frame) if np.isfinite(x)]
    csv.write_text("\n".join(rows) + "\n")
    cal.write_text("type: scale_offset\nscale: 1.0\noffset: [0.0, 0.0]\nflip_y: false\n"
                   "tank_size: 30.0\n")
    domain = DOMAINS.next()
    with NodeProcess("jelly_sim_node.ros.sim_node", domain, ["-p", "start_paused:=true"]) as sim, \
            NodeProcess(FIT, domain, ["-p", "window:=15.0", "-p", "fit_period:=5.0",
                                      "-p", "min_frames:=100", "-p", "auto_calibrate:=true",
                                      "-p", f"calibrate_keys:={','.join(CALIBRATED)}"]
                        ) as fit, Probe(domain) as probe:
        fits = probe.collect(JointState, topics.FIT, qos.qos_for(topics.FIT), reports.msg_to_metrics)
        events = probe.collect(String, topics.TWIN_EVENTS, qos.qos_for(topics.TWIN_EVENTS),
                               lambda m: m.data)
        diagnostics = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        ready = probe.spin_until(
            lambda: latest(diagnostics, FIT_NAME).get("tank_size", "unknown") != "unknown",
            STARTUP)
        assert ready, f"the fit node has no tank:\n{fit.output()}\n{sim.output()}"
        with NodeProcess("jelly_analysis_node.ros.bridge_node", domain,
                         ["-p", f"source:={csv}", "-p", f"calibration_file:={cal}",
                          "-p", f"fps:={FPS}", "-p", "wait_for_subscribers:=2"]) as bridge:
            bridge_name = f"jelly_bridge_node: {csv.name}"
            replayed = probe.spin_until(
                lambda: latest(diagnostics, bridge_name).get("finished") == "true", 90.0)
            assert replayed, f"the replay did not finish:\n{bridge.output()}"
        settled = probe.spin_until(
            lambda: latest(diagnostics, FIT_NAME).get("fit_running") == "false"
            and latest(diagnostics, FIT_NAME).get("calibrating") == "false", 60.0)
        assert settled, fit.output()
        probe.spin_for(1.5)  # the last calibration's answer and a fresh status
        v0, omega = probe.get_parameters("jelly_sim_node", ["swimming.v0", "bell.omega"])
        yield {"fits": [m for _, m in fits], "events": [e for _, e in events],
               "status": latest(diagnostics, FIT_NAME), "v0": v0, "omega": omega,
               "alive": (sim.alive(), fit.alive()), "output": fit.output()}


def test_the_estimates_hold_the_truth(calibrated):
    fits, status = calibrated["fits"], calibrated["status"]
    # /diagnostics (1 Hz) may not yet count the last fit published
    assert len(fits) >= 2 and len(fits) - 1 <= int(status["fits_done"]) <= len(fits), \
        calibrated["output"]
    for fit in fits:
        keys = [k for k in fit if not k.endswith(("_lo", "_hi"))]
        assert list(fit) == [n for k in keys for n in (k, f"{k}_lo", f"{k}_hi")]
        assert fit["swimming.v0_lo"] <= 0.25 <= fit["swimming.v0_hi"]
        assert fit["swimming.v0_lo"] > BASE_V0
        if "noise.d_theta" in fit:
            assert fit["noise.d_theta_lo"] <= 1.0 <= fit["noise.d_theta_hi"], fits
    assert status["animals"] == "39" and float(status["tank_size"]) == pytest.approx(
        30.0 * 39 / 41)
    assert float(status["fps"]) == pytest.approx(FPS) and float(status["window_span"]) <= 15.0
    assert "swimming.v0" in status["identified_keys"]
    assert "walls.turning_rate: " in status["not_identified_keys"]  # with its reason
    assert 0 < float(status["free_swimming_fraction"]) <= 1
    assert float(status["tracker_noise_sigma"]) == pytest.approx(0.01, rel=0.1)


def test_auto_calibrate_sets_the_sim_node_once(calibrated):
    fits, events, status = calibrated["fits"], calibrated["events"], calibrated["status"]
    v0_events = [e for e in events if "swimming.v0" in e]
    assert len(v0_events) == 1, events
    assert f"swimming.v0 {BASE_V0:.4g} -> " in v0_events[0] and "set" in v0_events[0]
    assert calibrated["v0"] in [f["swimming.v0"] for f in fits]  # an estimate, as published
    # the pulse is not a key to calibrate: it is held, not fitted, and the twin keeps it
    assert not any("bell.omega" in f or "swimming.jv" in f for f in fits)
    assert "bell.omega: not fitted" in status["not_identified_keys"]
    assert calibrated["omega"] == 7.54
    assert not any("bell.omega" in e or "swimming.jv" in e for e in events)
    assert len(fits) >= 2  # and every later fit's interval holds the value set
    assert int(status["calibrations"]) == len(events)
    assert int(status["parameters_rejected"]) == int(status["calibration_failures"]) == 0
    assert calibrated["alive"] == (True, True)


def test_bad_frames_a_missing_or_refusing_target_and_busy_fits_are_counted(recording):
    """The fit node alone (tank_size given: frames in tank metres), fed by the probe: frames
    without x, without points and without a finite point; then the recording at five times
    real time (its stamps are the clock) with fits due every second of it, so most fall due
    while one runs; the target first has no parameter services, then is a node whose
    swimming.v0 allows at most 0.1 (and which has the sim node's other model parameters)."""
    tracks, dx, inner = recording
    domain = DOMAINS.next()
    with NodeProcess(FIT, domain, ["-p", f"tank_size:={inner}", "-p", "window:=10.0",
                                   "-p", "fit_period:=1.0", "-p", "auto_calibrate:=true",
                                   "-p", "target_node:=/fake_sim", "-p", "service_timeout:=2.0",
                                   "-p", "n_bootstrap:=2"]) as proc, \
            Probe(domain) as probe:
        pub = probe.publisher(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        events = probe.collect(String, topics.TWIN_EVENTS, qos.qos_for(topics.TWIN_EVENTS),
                               lambda m: m.data)
        diagnostics = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        assert probe.wait_for_subscribers(pub, 1, STARTUP), proc.output()
        no_x = cv.agents_to_cloud(np.zeros((2, 2)), stamp=1.0)
        no_x.fields = [f for f in no_x.fields if f.name != "x"]
        bad = [(pub, no_x), (pub, cv.agents_to_cloud(np.empty((0, 2)), stamp=1.0)),
               (pub, cv.agents_to_cloud(np.full((3, 2), np.nan), stamp=1.0))]
        counted = lambda: (int(latest(diagnostics, FIT_NAME).get("malformed_frames", 0)) >= 1
                           and int(latest(diagnostics, FIT_NAME).get("empty_frames", 0)) >= 2)
        assert probe.publish_until(bad, counted, timeout=STARTUP), proc.output()
        assert "no field 'x'" in latest(diagnostics, FIT_NAME)["last_malformed"]

        def replay(frames: range) -> None:
            for k in frames:
                pub.publish(cv.agents_to_cloud(tracks.positions[k] - dx, ids=tracks.ids,
                                               stamp=10.0 + tracks.time[k]))
                probe.spin_for(0.02)

        def after(key: str, count: int) -> bool:
            return int(latest(diagnostics, FIT_NAME).get(key, 0)) >= count

        replay(range(150))
        assert probe.spin_until(lambda: after("calibration_failures", 1), 60.0), proc.output()
        assert any("/fake_sim" in e and "not available" in e for _, e in events)

        fake = rclpy.create_node("fake_sim", context=probe.context)
        fake.declare_parameter("swimming.v0", 0.05, ParameterDescriptor(
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=0.1)]))
        for key, value in load_config().flat().items():  # the others, as the sim node has them
            if isinstance(value, float) and not fake.has_parameter(key):
                fake.declare_parameter(key, value)
        probe.executor.add_node(fake)
        probe.spin_for(2.0)  # the fit node discovers the target's services
        replay(range(150, tracks.n_frames))
        assert probe.spin_until(lambda: after("parameters_rejected", 2), 60.0), proc.output()
        status = latest(diagnostics, FIT_NAME)
        assert int(status["fits_skipped"]) >= 1 and int(status["fits_done"]) >= 2
        refused = [e for _, e in events if "refused" in e]
        assert len(refused) >= 2  # each fit tries again
        assert "swimming.v0 0.05 -> " in refused[0] and "Max: 0.1" in refused[0]  # its reason
        assert fake.get_parameter("swimming.v0").value == 0.05
        assert math.isclose(float(status["tank_size"]), inner) and proc.alive()
        probe.executor.remove_node(fake)
        fake.destroy_node()
