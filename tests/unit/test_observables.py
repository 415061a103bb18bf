"""The fit-quality observables against known truth: straight-line and persistent random-walk
tracks built here (speeds, MSD, heading autocorrelation, polarisation), the simulator with
a known heading noise (exp(-t/tau_p)), lattices and uniform points (nearest-neighbour and
wall distances), the library's own frame statistics (R, Hex, CSD); the distances are 0 for
identical data and grow, by known amounts, with the difference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jelly_analysis_node.observables import (
    COLLECTIVE,
    INDIVIDUAL,
    NAMES,
    Observables,
    distance_rule,
    distances,
)
from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry
from jelly_analysis_node.tracking.tracks import QAReport, Tracks

TANK = TankGeometry.walled(30.0, 41)
FPS = 10.0


def make_tracks(pos: np.ndarray, fps: float | None = FPS) -> Tracks:
    frames = np.arange(pos.shape[0])
    return Tracks(frames=frames, time=frames / (fps or math.nan), ids=np.arange(pos.shape[1]),
                  positions=pos, fps=fps, units="m", format="synthetic", source="synthetic",
                  qa=QAReport("synthetic", "synthetic"))


def straight_lines(speeds: np.ndarray, headings: np.ndarray, duration: float = 30.0,
                   start: np.ndarray | None = None, seed: int = 0) -> Tracks:
    """Agents moving on straight lines at constant ``speeds`` [m/s] and ``headings`` [rad]."""
    rng = np.random.default_rng(seed)
    n = speeds.size
    start = rng.uniform(10.0, 20.0, (n, 2)) if start is None else start
    t = np.arange(round(duration * FPS) + 1) / FPS
    velocity = speeds[:, None] * np.column_stack([np.cos(headings), np.sin(headings)])
    return make_tracks(start[None] + t[:, None, None] * velocity[None])


def persistent_walks(n: int, speed: float, persistence: float, duration: float,
                     seed: int = 0, fps: float = 50.0) -> Tracks:
    """Constant-speed agents whose heading diffuses with D_r = 1 / tau_p (active Brownian
    motion, no walls): <e(0) e(t)> = exp(-t / tau_p), MSD = 2 V^2 tau_p^2 (t / tau_p - 1 +
    exp(-t / tau_p))."""
    rng = np.random.default_rng(seed)
    steps = round(duration * fps)
    dt = 1.0 / fps
    theta = rng.uniform(0, 2 * np.pi, n) + np.cumsum(
        rng.normal(0.0, math.sqrt(2.0 * dt / persistence), (steps, n)), axis=0)
    velocity = speed * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    pos = np.concatenate([np.zeros((1, n, 2)), np.cumsum(velocity * dt, axis=0)]) + 15.0
    return make_tracks(pos, fps)


def triangular_lattice(a: float, rows: int, cols: int, origin=(5.0, 5.0)) -> np.ndarray:
    j, i = np.mgrid[0:rows, 0:cols]
    x = a * (i + 0.5 * (j % 2))
    y = a * j * np.sqrt(3) / 2
    return np.column_stack([x.ravel(), y.ravel()]) + origin


def test_straight_constant_speed_motion():
    rng = np.random.default_rng(1)
    speeds = rng.uniform(0.05, 0.2, 200)
    tracks = straight_lines(speeds, np.full(speeds.size, 0.7))
    result = Observables(TANK, quantiles=20).compute(tracks).result
    speed = result.curves["speed"]
    np.testing.assert_allclose(speed.y, np.quantile(speeds, speed.x), rtol=1e-9)
    msd = result.curves["msd"]
    np.testing.assert_allclose(msd.y, np.mean(speeds ** 2) * msd.x ** 2, rtol=1e-9)
    np.testing.assert_allclose(result.curves["heading_autocorrelation"].y, 1.0, atol=1e-12)
    np.testing.assert_allclose(result.curves["polarisation"].y, 1.0, atol=1e-12)
    assert msd.x[0] == pytest.approx(1.0) and msd.x[-1] == pytest.approx(10.0)


def test_persistent_random_walk_msd_and_heading_autocorrelation():
    tau_p, speed = 4.0, 0.1
    tracks = persistent_walks(300, speed, tau_p, duration=40.0)
    result = Observables(TANK, max_lag=12.0).compute(tracks).result
    msd = result.curves["msd"]
    t = msd.x
    theory = 2 * speed ** 2 * tau_p ** 2 * (t / tau_p - 1 + np.exp(-t / tau_p))
    np.testing.assert_allclose(msd.y, theory, rtol=0.05)
    # from ballistic (log-log slope 2) towards diffusive (slope 1)
    slope = np.diff(np.log(msd.y)) / np.diff(np.log(t))
    np.testing.assert_allclose(slope, np.diff(np.log(theory)) / np.diff(np.log(t)), atol=0.1)
    assert slope[0] > 1.8 and slope[-1] < 1.5
    heading = result.curves["heading_autocorrelation"]
    # a chord's heading is the mean over the chord c: the lag shortens by c / 3
    lag = heading.x - result.chord / 3
    np.testing.assert_allclose(heading.y, np.exp(-lag / tau_p), atol=0.03)


def test_heading_autocorrelation_of_the_simulator_decays_with_its_persistence_time():
    from jelly_sim_node import load_config
    from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

    lam, d_theta = 2.0, 0.4  # tau_p = lambda^2 / D_theta = 10 s
    tau_p = lam ** 2 / d_theta
    cfg = load_config(overrides={
        "agents.n": 64, "agents.init_box": 12.0, "tank.size": 30.0, "tank.cells": 41,
        "run.dt": frame_step(FPS), "noise.lambda_theta": lam, "noise.d_theta": d_theta,
        "signaling.eps_phi0": 0.0, "flow.kind": "none"})
    tracks = simulate_tracks(cfg, FPS, 150.0, seed=3)
    curve = Observables(TANK, names=["heading_autocorrelation"]).compute(tracks).result.curves[
        "heading_autocorrelation"]
    t = curve.x
    # the integrated OU turning rate, seen through chords of 1 s (the lag shortens by 1/3 s)
    ou = np.exp(-(t - 1 / 3 - (1 - np.exp(-lam * t)) / lam) / tau_p)
    np.testing.assert_allclose(curve.y, ou, atol=0.04)
    far = t >= 2.0  # beyond 1/lambda the decay is exp(-t / tau_p)
    decay = -np.polyfit(t[far], np.log(curve.y[far]), 1)[0]
    assert 1.0 / decay == pytest.approx(tau_p, rel=0.2)


def test_polarisation_of_independent_headings_is_about_one_over_root_n():
    n = 256
    tracks = persistent_walks(n, 0.1, 1.0, duration=120.0, fps=10.0, seed=2)
    polarisation = Observables(TANK, names=["polarisation"], frame_interval=2.0).compute(
        tracks).result.curves["polarisation"].y
    # the mean length of the sum of n random unit vectors / n: sqrt(pi / (4 n))
    assert polarisation.mean() == pytest.approx(math.sqrt(math.pi / (4 * n)), rel=0.2)


def test_nearest_neighbour_distances_of_a_lattice():
    a = 0.7
    lattice = triangular_lattice(a, 12, 12)
    tracks = make_tracks(np.repeat(lattice[None], 30, axis=0))
    result = Observables(TANK, names=COLLECTIVE).compute(tracks).result
    np.testing.assert_allclose(result.curves["nearest_neighbour_distance"].y, a, rtol=1e-9)
    # links shorter than R_c = 0.5 m do not exist: every agent is its own cluster
    np.testing.assert_array_equal(result.curves["csd"].y, 1.0)


def test_wall_distance_of_uniform_points():
    rng = np.random.default_rng(3)
    dx = TANK.dx
    width = TANK.size - 2 * dx  # the fluid square inside the ring of wall cells
    pos = rng.uniform(dx, TANK.size - dx, (40, 500, 2))
    curve = Observables(TANK, names=["wall_distance"], frame_interval=0.1).compute(
        make_tracks(pos)).result.curves["wall_distance"]
    # P(d <= s) = 1 - (1 - 2 s / W)^2 for the distance d to the square's edge
    np.testing.assert_allclose(curve.y, width / 2 * (1 - np.sqrt(1 - curve.x)), rtol=0.03,
                               atol=0.01)


def _spread(rng, n_agents):
    return rng.uniform(2.0, 10.0, (60, n_agents, 2))


def _far_corners(rng, n_agents):
    """Four agents in the north-east corner, the others in the two western corners: some
    of the four's m nearest are the south-western agents across the tank's diagonal."""
    pos = rng.uniform(1.0, 2.0, (60, n_agents, 2))
    pos[:, :4] += 27.0
    pos[:, 4:20, 1] += 27.0
    return pos


# below and above m = 24 agents (one query per frame, one for all frames)
@pytest.mark.parametrize(("layout", "n_agents"),
                         [(_spread, 10), (_spread, 80), (_far_corners, 40)])
def test_frame_statistics_are_the_librarys(layout, n_agents):
    rng = np.random.default_rng(n_agents)
    pos = layout(rng, n_agents)
    pos[rng.random(pos.shape[:2]) < 0.1] = np.nan
    pos[:, :4][np.isnan(pos[:, :4])] = 28.0  # the far corner stays occupied
    result = Observables(TANK, names=["R", "hex", "csd"], frame_interval=0.5,
                         cluster_radius=0.8, quantiles=40).compute(make_tracks(pos)).result
    sampled = np.arange(5, 55, 5)  # chord 10 frames: centres 5, 10, ... 50
    np.testing.assert_allclose(result.curves["R"].x, sampled / FPS)
    stats = SwarmStatistics(TANK, cluster_radius=0.8, voronoi=False)
    frames = [stats.compute(pos[k]) for k in sampled]
    np.testing.assert_allclose(result.curves["R"].y, [f.R for f in frames], rtol=1e-12)
    np.testing.assert_allclose(result.curves["hex"].y, [f.hex for f in frames], rtol=1e-12)
    sizes = np.concatenate([np.repeat(np.arange(f.cluster_size_counts.size),
                                      f.cluster_size_counts) for f in frames])
    levels = result.curves["csd"].x
    np.testing.assert_array_equal(result.curves["csd"].y,
                                  np.quantile(sizes, levels, method="inverted_cdf"))


def test_cluster_sizes_of_separate_groups():
    rng = np.random.default_rng(4)
    centres = triangular_lattice(4.0, 4, 5)
    groups = centres[:, None] + rng.uniform(-0.1, 0.1, (centres.shape[0], 5, 2))
    pos = np.repeat(groups.reshape(1, -1, 2), 20, axis=0)
    curve = Observables(TANK, names=["csd"]).compute(make_tracks(pos)).result.curves["csd"]
    np.testing.assert_array_equal(curve.y, 5.0)


def test_distances_are_zero_for_identical_data_and_grow_by_known_amounts():
    rng = np.random.default_rng(5)
    speeds = rng.uniform(0.05, 0.2, 100)
    headings = rng.uniform(0, 2 * np.pi, 100)
    start = rng.uniform(10.0, 20.0, (100, 2))
    observables = Observables(TANK)

    def scaled(factor):
        return observables.compute(straight_lines(factor * speeds, headings, start=start)
                                   ).result

    base = scaled(1.0)
    same = distances(base, scaled(1.0))
    assert set(same) == set(NAMES) and all(v == 0.0 for v in same.values())
    for factor in (1.1, 1.3):
        d = distances(base, scaled(factor))
        assert d["speed"] == pytest.approx(factor - 1.0, rel=1e-6)  # relative Wasserstein
        assert d["msd"] == pytest.approx(2 * math.log(factor), rel=1e-6)  # ln MSD ratio
        assert d["heading_autocorrelation"] == pytest.approx(0.0, abs=1e-12)
    near, far = (distances(base, scaled(f)) for f in (1.1, 1.3))
    changed = ["speed", "msd", "wall_distance", "nearest_neighbour_distance", "R", "density"]
    assert all(far[name] > near[name] > 0 for name in changed)


def test_series_and_map_distances():
    rng = np.random.default_rng(6)
    pos = rng.uniform(1.0, 14.0, (40, 100, 2))
    observables = Observables(TANK, names=["R", "hex", "density"])
    base = observables.compute(make_tracks(pos)).result
    # about the origin: every distance doubles, the angles stay (Hex is scale-free)
    doubled = observables.compute(make_tracks(2 * pos)).result
    d = distances(base, doubled)
    r = base.curves["R"].y
    assert d["R"] == pytest.approx(np.sqrt(np.mean(r ** 2)) / np.mean(r), rel=1e-9)
    assert d["hex"] == pytest.approx(0.0, abs=1e-12)
    # all the agents of one half of the tank against the other half: no common cell
    west = observables.compute(make_tracks(pos * [0.5, 1.0] + [0.5, 0.5])).result
    east = observables.compute(make_tracks(pos * [0.5, 1.0] + [15.5, 0.5])).result
    assert distances(west, east)["density"] == pytest.approx(1.0)


def test_summaries_are_the_curves_flattened():
    tracks = persistent_walks(40, 0.1, 5.0, duration=30.0, fps=10.0)
    result = Observables(TANK, names=COLLECTIVE, density_cells=4).compute(tracks).result
    summaries = result.summaries()
    assert list(summaries) == list(COLLECTIVE)
    assert summaries["density"].shape == (16,)
    assert summaries["R"].shape == (result.n_frames_sampled,)
    with pytest.raises(KeyError, match="speed"):
        result.summaries(["speed"])
    assert all(distance_rule(name) for name in INDIVIDUAL + COLLECTIVE)


def test_bad_input_is_named():
    pos = np.random.default_rng(7).uniform(1.0, 9.0, (50, 5, 2))
    with pytest.raises(ValueError, match="frame rate"):
        Observables(TANK).compute(make_tracks(pos, fps=None))
    with pytest.raises(ValueError, match="every position is NaN"):
        Observables(TANK).compute(make_tracks(np.full((50, 5, 2), np.nan)))
    with pytest.raises(ValueError, match="unknown statistics"):
        Observables(TANK, names=["speed", "swimming"])
    with pytest.raises(ValueError, match="max_lag"):
        Observables(TANK, chord=2.0, max_lag=1.0)
    a = Observables(TANK, names=["msd"]).compute(make_tracks(pos)).result
    b = Observables(TANK, names=["msd"], n_lags=4).compute(make_tracks(pos)).result
    with pytest.raises(ValueError, match="msd"):
        distances(a, b)


def test_frames_without_animals_leave_gaps_in_the_series():
    pos = np.random.default_rng(8).uniform(1.0, 9.0, (60, 40, 2))
    pos[20:40] = np.nan  # nobody seen for 2 s
    pos[45, 1:] = np.nan  # one animal alone
    result = Observables(TANK, names=COLLECTIVE).compute(make_tracks(pos)).result
    r = result.curves["R"]
    empty = (r.x >= 2.0) & (r.x < 4.0)
    assert np.isnan(r.y[empty]).all() and np.isfinite(r.y[~empty & (r.x != 4.5)]).all()
    assert np.isnan(result.curves["polarisation"].y[empty]).all()
    assert result.curves["csd"].n_samples > 0
