"""jelly-forecast-node over real DDS: observed frames of a synthetic tank in, a forecast
(metrics and density at t0 + horizon) and later its scores against the frame the tank showed
then; the fit's estimates taken over; malformed and empty frames counted without a crash."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from ros_helpers import DomainIds, NodeProcess, Probe
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField
from std_msgs.msg import String

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import simulate_tracks
from jelly_sim_node.twin.forecast import METRICS
from jelly_sim_node.twin.scores import SCORED

DOMAINS = DomainIds("test_ros_forecast_node")
STARTUP = 30.0  # [s] bound on start-up plus discovery (numba cache loads, 2 shared cores)
HORIZON, MEMBERS = 3.0, 2
FPS = 10.0


def stamp(msg) -> float:
    return cv.stamp_to_sec(msg.header.stamp)


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    """A forecast node on the twin of a synthetic 10 m tank of 40 agents, a probe, and the
    tank's recording (10 fps, 1 cm noise, 2 % of the points lost)."""
    cfg = load_config(overrides={"agents.n": 40, "agents.init_box": 3.0, "tank.size": 10.0,
                                 "tank.cells": 21, "signaling.eps_phi0": 0.0,
                                 "flow.kind": "none", "swimming.v0": 0.3})
    path = tmp_path_factory.mktemp("forecast") / "twin.yaml"
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    observed = tracked(simulate_tracks(cfg, FPS, 10.0, seed=3), noise=0.01, missing=0.02,
                       swaps=0, seed=3)
    domain = DOMAINS.next()
    with NodeProcess("jelly_sim_node.ros.forecast_node", domain, [
            "-p", f"config_file:={path}", "-p", f"forecast_horizon:={HORIZON}",
            "-p", f"forecast_members:={MEMBERS}", "-p", "forecast_period:=4.0",
            "-p", "seed:=5"]) as proc, Probe(domain) as probe:
        streams = {
            "metrics": probe.collect(JointState, topics.FORECAST_METRICS, qos.METRICS_QOS),
            "density": probe.collect(Image, topics.FORECAST_DENSITY, qos.METRICS_QOS),
            "skill": probe.collect(JointState, topics.FORECAST_SKILL, qos.METRICS_QOS),
            "events": probe.collect(String, topics.TWIN_EVENTS, qos.METRICS_QOS,
                                    lambda m: m.data),
            "diagnostics": probe.collect(DiagnosticArray, topics.DIAGNOSTICS,
                                         qos.DIAGNOSTICS_QOS),
        }
        pub = probe.publisher(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        assert probe.wait_for_subscribers(pub, timeout=STARTUP), proc.output()
        assert probe.spin_until(lambda: streams["diagnostics"], STARTUP), proc.output()
        yield proc, probe, streams, pub, observed


def last_values(streams) -> dict[str, str]:
    for _, msg in reversed(streams["diagnostics"]):
        for status in msg.status:
            if status.name.endswith("forecasts"):
                return reports.diagnostic_values(status)
    return {}


def test_a_forecast_is_published_and_scored_against_the_later_frame(node):
    proc, probe, streams, pub, observed = node
    for k, t in enumerate(observed.time):  # twice the tank's speed: the stamps are its time
        pub.publish(cv.agents_to_cloud(observed.positions[k], ids=observed.ids, stamp=float(t)))
        probe.spin_for(0.05)
    scored = lambda: [line for _, line in streams["events"] if line.startswith("forecast scored")]
    assert probe.spin_until(lambda: streams["skill"] and scored(), 60.0), proc.output()

    forecast = streams["metrics"][0][1]
    values = reports.msg_to_metrics(forecast)
    t0 = values["t0"]
    assert 1.0 <= t0 < 2.0  # the first frame one motion window after the first
    assert stamp(forecast) == pytest.approx(t0 + HORIZON, abs=1e-6)
    assert (values["horizon"], values["members"]) == (HORIZON, MEMBERS)
    for name in METRICS:
        assert math.isfinite(values[name]) and math.isfinite(values[f"{name}_spread"])
        assert values[f"{name}_lo"] <= values[name] <= values[f"{name}_hi"]

    density = streams["density"][0][1]
    assert stamp(density) == stamp(forecast)
    grid = cv.image_to_grid(density)
    assert grid.shape == (21, 21) and np.isnan(grid[0]).all()  # walls
    k0 = round(t0 * FPS)
    seen = int(np.isfinite(observed.positions[k0]).all(axis=1).sum())
    assert np.nansum(grid) * (10.0 / 21) ** 2 == pytest.approx(seen, rel=1e-5)

    skill = streams["skill"][0][1]
    scores = reports.msg_to_metrics(skill)
    assert stamp(skill) == stamp(forecast)
    assert set(scores) == {"t0", "horizon"} | {
        f"{m}_{s}" for m in SCORED for s in ("crps", "crps_persistence", "crps_uncalibrated",
                                             "skill_persistence", "skill_uncalibrated")}
    assert all(math.isfinite(v) for k, v in scores.items() if "_crps" in k), scores
    events = [line for _, line in streams["events"]]
    assert any(line.startswith(f"forecast issued at t0 = {t0:.3f} s") for line in events)
    assert f"(t0 = {t0:.3f} s, {HORIZON:g} s ahead): skill vs persistence R " in scored()[0]
    assert probe.spin_until(lambda: int(last_values(streams).get("forecasts_scored", 0)) >= 1,
                            5.0)
    assert float(last_values(streams)["worker_wall_s"]) > 0


def test_bad_frames_are_counted_the_fit_followed_and_the_node_carries_on(node):
    proc, probe, streams, pub, _ = node
    bad = PointCloud2(height=1, width=3, point_step=4, row_step=12, is_dense=True)
    bad.fields = [PointField(name="y", offset=0, datatype=PointField.FLOAT32, count=1)]
    bad.data = bytes(12)
    empty = cv.agents_to_cloud(np.empty((0, 2)), stamp=50.0)
    lost = cv.agents_to_cloud(np.full((4, 2), np.nan), stamp=50.1)
    fit = probe.publisher(JointState, topics.FIT, qos.METRICS_QOS)
    estimates = reports.metrics_to_msg({"swimming.v0": 0.21, "swimming.v0_lo": 0.2,
                                   "swimming.v0_hi": 0.22, "noise.d_theta": math.nan})

    def counted() -> bool:
        v = last_values(streams)
        return (int(v.get("frames_malformed", 0)) >= 1 and int(v.get("frames_empty", 0)) >= 2
                and v.get("swimming.v0") == "0.21")

    assert probe.publish_until([(pub, bad), (pub, empty), (pub, lost), (fit, estimates)],
                               counted, timeout=20.0), proc.output()
    v = last_values(streams)
    assert "no field 'x'" in v["last_error"] and int(v["fit_updates"]) >= 1
    assert v["noise.d_theta"] == "0.1"  # NaN: not identified, kept
    assert proc.alive()
