"""The sim-vs-observed comparison (ROS-free): distances between distributions against hand
values, windows, and the metrics of identical streams."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jelly_analysis_node import comparison as cmp
from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry

TANK = TankGeometry.walled(30.0, 41)


def frame(seed: int, n: int = 120):
    rng = np.random.default_rng(seed)
    return SwarmStatistics(TANK, cluster_radius=0.5).compute(rng.uniform(1, 29, (n, 2)))


def test_ks_and_wasserstein_distances_of_known_distributions():
    a = np.array([0.0, 1.0])  # every cluster has one agent
    b = np.array([0.0, 0.5, 0.5])  # half the clusters are pairs
    assert cmp.ks_distance(a, b) == 0.5
    assert cmp.wasserstein_distance(a, b) == 0.5  # the mean size differs by 0.5 agents
    assert cmp.ks_distance(a, a) == 0.0 and cmp.wasserstein_distance(b, b) == 0.0
    assert math.isnan(cmp.ks_distance(a, np.full(3, np.nan)))


def test_hellinger_distance_bounds():
    p = np.zeros((4, 4))
    p[0, 0] = 1
    q = np.zeros((4, 4))
    q[3, 3] = 2
    assert cmp.hellinger_distance(p, p * 7) == 0.0  # normalised: only the pattern counts
    assert cmp.hellinger_distance(p, q) == 1.0  # disjoint
    assert math.isnan(cmp.hellinger_distance(p, np.zeros((4, 4))))
    assert math.isnan(cmp.hellinger_distance(p, np.ones((3, 3))))
    assert math.isnan(cmp.hellinger_distance(None, p))


def test_identical_streams_compare_to_zero():
    sim, obs = cmp.MetricsWindow(10.0), cmp.MetricsWindow(10.0)
    for k in range(5):
        m = frame(k)
        sim.add(k * 0.5, m)
        obs.add(k * 0.5, m)
    values = cmp.compare(sim, obs)
    assert set(values) == set(cmp.COMPARISON_SERIES)
    for name in ("R_difference", "hex_difference", "mean_cluster_size_difference",
                 "csd_distance", "csd_wasserstein", "density_distance", "time_offset"):
        assert values[name] == pytest.approx(0.0, abs=1e-12), name
    assert values["window_frames_sim"] == 5


def test_window_keeps_recent_frames_and_restarts_when_time_goes_back():
    w = cmp.MetricsWindow(window=2.0)
    for k in range(10):
        w.add(float(k), frame(k))
    assert len(w) == 3  # t = 7, 8, 9
    w.add(1.0, frame(11))  # a looping replay: a new window
    assert len(w) == 1 and w.latest_time == 1.0
    with pytest.raises(ValueError):
        cmp.compare(w, cmp.MetricsWindow())
