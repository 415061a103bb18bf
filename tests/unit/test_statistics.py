"""Swarm statistics (paper "Statistical Analysis", Appendix C) against independent truths:
lattices, Poisson points, hand-built clusters, freud, and the time-series algebra."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from jelly_analysis_node import timeseries as ts
from jelly_analysis_node.statistics import (
    FrameNeighbours,
    SwarmStatistics,
    TankGeometry,
    cluster_labels,
    default_cluster_radius,
    density_map,
    find_clusters,
    hexatic_order,
    mean_square_distance,
    tracer_at,
    tracer_ratio,
)

TANK = TankGeometry.walled(90.0, 41)


def rotate(points, angle, about=(45.0, 45.0)):
    c, s = np.cos(angle), np.sin(angle)
    about = np.asarray(about)
    return (points - about) @ np.array([[c, s], [-s, c]]) + about


def triangular_lattice(a, rows, cols, origin=(20.0, 20.0)):
    j, i = np.mgrid[0:rows, 0:cols]
    x = a * (i + 0.5 * (j % 2))
    y = a * j * np.sqrt(3) / 2
    return np.column_stack([x.ravel(), y.ravel()]) + origin


def square_lattice(a, rows, cols, origin=(20.0, 20.0)):
    j, i = np.mgrid[0:rows, 0:cols]
    return np.column_stack([a * i.ravel(), a * j.ravel()]) + origin


def interior(points, margin):
    lo, hi = points.min(axis=0) + margin, points.max(axis=0) - margin
    return np.all((points > lo) & (points < hi), axis=1)


# -- lattices -------------------------------------------------------------------------------------

def test_triangular_lattice_first_shell_is_perfectly_hexatic_with_r_equal_to_spacing():
    a = 0.7
    lattice = triangular_lattice(a, 30, 30)
    inner = interior(lattice, 4 * a)
    points = rotate(lattice, 0.3)  # rotated: no axis-aligned luck
    m6 = SwarmStatistics(TANK, n_nearest=6, m_nearest=6).compute(points)
    assert np.allclose(np.abs(m6.bond_order[inner]), 1.0, atol=1e-9)
    assert np.allclose(np.abs(m6.bond_order_voronoi[inner]), 1.0, atol=1e-9)
    assert np.allclose(np.sqrt(m6.mean_square_distance[inner]), a, rtol=1e-9)
    # The Delaunay neighbours of an interior agent are its six first-shell neighbours.
    assert np.allclose(np.sqrt(m6.mean_square_distance_voronoi[inner]), a, rtol=1e-9)


def test_hex_with_24_neighbours_is_small_even_on_a_perfect_triangular_lattice():
    # The 24 nearest are shells a (6, +1 each), sqrt(3) a (6, at 30 deg: -1 each), 2a (6, +1)
    # and 6 of the 12 at sqrt(7) a (exp(6 i delta) = exp(+-i 6 atan(sqrt(3)/5))).
    a = 1.0
    points = triangular_lattice(a, 40, 40)
    inner = interior(points, 6 * a)
    psi = SwarmStatistics(TANK, m_nearest=24).compute(points).bond_order[inner]
    z7 = np.exp(6j * np.arctan(np.sqrt(3) / 5))
    low = abs(6 + 6 * z7.real) / 24  # the six sqrt(7) bonds cancel in imaginary part
    high = abs(6 + 6 * z7) / 24  # all six on one side
    assert np.all(np.abs(psi) >= low - 1e-9) and np.all(np.abs(psi) <= high + 1e-9)
    assert high < 0.3


def test_square_lattice_has_no_hexatic_order_and_known_r():
    a = 0.8
    lattice = square_lattice(a, 40, 40)
    inner = interior(lattice, 5 * a)
    points = rotate(lattice, 0.2)
    metrics = SwarmStatistics(TANK).compute(points)
    # 24 nearest = complete shells 1, sqrt 2, 2, sqrt 5, sqrt 8 (4-fold each): sum is 0.
    assert np.allclose(np.abs(metrics.bond_order[inner]), 0.0, atol=1e-9)
    assert metrics.hex < 0.1  # edge agents only
    # 6 nearest: 4 at a and 2 at sqrt(2) a -> <r^2> = 4/3 a^2.
    assert np.allclose(metrics.mean_square_distance[inner], 4 / 3 * a * a, rtol=1e-9)


def test_uniform_random_points_match_poisson_nearest_neighbour_distances():
    rng = np.random.default_rng(3)
    side, n = 80.0, 20000
    rho = n / side**2
    points = rng.uniform(5.0, 5.0 + side, (n, 2))
    nb = FrameNeighbours(points, k_nearest=6)
    inner = interior(nb.points, 5 / np.sqrt(rho))  # every neighbour of these is in the box
    # Clark-Evans: <r_1> = 1 / (2 sqrt(rho)); Poisson: <r_k^2> = k / (pi rho), so
    # <<r^2>_n> = (n + 1) / (2 pi rho).
    assert nb.nearest_distance[inner].mean() == pytest.approx(0.5 / np.sqrt(rho), rel=0.015)
    R, r2 = mean_square_distance(nb, 6)
    assert np.sqrt(r2[inner].mean()) == pytest.approx(np.sqrt(7 / (2 * np.pi * rho)), rel=0.015)
    # The whole frame, edges included, is only a little larger.
    assert R == pytest.approx(np.sqrt(7 / (2 * np.pi * rho)), rel=0.03)
    assert R > np.sqrt(r2[inner].mean())


def test_measures_do_not_depend_on_position_or_orientation_of_the_swarm():
    rng = np.random.default_rng(4)
    points = rng.uniform(30, 60, (400, 2))
    stats = SwarmStatistics(TANK, cluster_radius=1.0)
    a = stats.compute(points)
    b = stats.compute(rotate(points, 1.1) + [3.0, -2.0])
    for name in ("R", "R_voronoi", "hex", "hex_voronoi", "mean_cluster_size",
                 "mean_cluster_size_per_agent", "cluster_size_p95"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9), name


# -- clusters ------------------------------------------------------------------------------------

def test_clusters_of_a_hand_built_configuration():
    r_c = 0.5
    chain = np.array([[10.0, 10.0], [10.4, 10.0], [10.8, 10.0], [10.8, 10.4]])  # linked
    pair = np.array([[20.0, 20.0], [20.49, 20.0]])  # just inside R_c
    apart = np.array([[30.0, 30.0], [30.5, 30.0]])  # exactly R_c: not linked (strict)
    alone = np.array([[40.0, 40.0]])
    points = np.concatenate([chain, pair, apart, alone])
    clusters = find_clusters(FrameNeighbours(points), r_c)
    assert clusters.sizes.tolist() == [4, 2, 1, 1, 1]
    assert clusters.size_counts.tolist() == [0, 3, 1, 0, 1]
    assert clusters.mean_size == pytest.approx(9 / 5)
    assert clusters.mean_size_per_agent == pytest.approx((16 + 4 + 1 + 1 + 1) / 9)
    assert clusters.size_p95 == 4  # 80 % of clusters have K <= 2, 100 % K <= 4
    assert clusters.distribution.sum() == pytest.approx(1.0)
    labels = SwarmStatistics(TANK, cluster_radius=r_c).compute(points).cluster_labels
    assert set(labels[:4]) == {0} and labels[4] == labels[5] == 1
    assert len(set(labels[6:])) == 3


def test_cluster_labels_of_a_frame_are_the_labels_of_its_statistics():
    """The one labelling rule: the pictures' labels are FrameMetrics.cluster_labels, lost
    tracks -1, on a Poisson swarm with real clusters and on a hand-built frame."""
    rng = np.random.default_rng(5)
    points = rng.uniform(30, 60, (600, 2))
    points[[3, 50, 400]] = np.nan
    labels, sizes = cluster_labels(points, 1.0)
    metrics = SwarmStatistics(TANK, cluster_radius=1.0).compute(points)
    np.testing.assert_array_equal(labels, metrics.cluster_labels)
    assert (labels[[3, 50, 400]] == -1).all()
    np.testing.assert_array_equal(np.bincount(labels[labels >= 0]), sizes)
    assert (np.diff(sizes) <= 0).all() and sizes[0] > 5  # largest first, real clusters
    assert np.bincount(sizes).tolist() == metrics.cluster_size_counts.tolist()
    frame = np.array([[10.0, 10.0], [10.3, 10.0], [10.6, 10.0], [20.0, 20.0], [20.3, 20.0],
                      [5.0, 25.0], [np.nan, np.nan], [15.0, 15.0]])
    labels, sizes = cluster_labels(frame, 0.5)
    assert labels.tolist() == [0, 0, 0, 1, 1, 2, -1, 3] and sizes.tolist() == [3, 2, 1, 1]
    labels, sizes = cluster_labels(np.empty((0, 2)), 0.5)
    assert labels.size == 0 and sizes.size == 0


def test_default_cluster_radius_is_the_papers_grid_1_value_up_to_60_m_and_grid_2_above():
    assert default_cluster_radius(30.0) == 0.5
    assert default_cluster_radius(60.0) == 0.5
    assert default_cluster_radius(60.01) == 1.0
    assert default_cluster_radius(90.0) == 1.0


@pytest.mark.parametrize("method", ["nearest", "delaunay"])
def test_dense_clusters_larger_than_the_neighbour_lists_stay_whole(method):
    rng = np.random.default_rng(5)
    # Two blobs of more than 24 agents within 0.3 m, 0.45 m apart: the links between them
    # are in no agent's 24-nearest list.
    blob_a = rng.uniform(0.0, 0.2, (60, 2)) + 50.0
    blob_b = rng.uniform(0.0, 0.2, (40, 2)) + [50.65, 50.0]
    bridge = np.array([[50.2, 50.1], [50.65, 50.1]])
    blob_c = rng.uniform(0.0, 0.2, (30, 2)) + 60.0
    points = np.concatenate([blob_a, blob_b, bridge, blob_c, [[70.0, 70.0]]])
    clusters = find_clusters(FrameNeighbours(points, k_nearest=24), 0.5, method)
    assert clusters.sizes.tolist() == [102, 30, 1]


@pytest.mark.parametrize("r_c", [0.3, 0.6, 1.2])
def test_delaunay_and_nearest_lists_give_the_same_clusters(r_c):
    rng = np.random.default_rng(9)
    centres = rng.uniform(20, 70, (30, 2))
    points = np.concatenate([rng.normal(c, 0.5, (25, 2)) for c in centres])
    parts = []
    for method, k in (("nearest", 24), ("nearest", 1), ("delaunay", 24)):
        labels = find_clusters(FrameNeighbours(points, k_nearest=k), r_c, method).labels
        parts.append({frozenset(np.flatnonzero(labels == k)) for k in np.unique(labels)})
    assert parts[0] == parts[1] == parts[2]


def test_triangulating_on_the_helper_thread_gives_the_same_measures():
    rng = np.random.default_rng(4)
    points = np.concatenate([rng.uniform(5, 85, (600, 2)), rng.normal(40, 1.0, (200, 2))])
    points[::50] = np.nan
    tank = TankGeometry.walled(90.0, 41)
    tracer = rng.uniform(0, 1, (41, 41))
    a = SwarmStatistics(tank, cluster_radius=1.0, overlap=True).compute(points, tracer)
    b = SwarmStatistics(tank, cluster_radius=1.0, overlap=False).compute(points, tracer)
    for name in ("R", "R_voronoi", "hex", "hex_voronoi", "mean_cluster_size", "tracer_ratio"):
        assert getattr(a, name) == getattr(b, name), name
    np.testing.assert_array_equal(a.cluster_labels, b.cluster_labels)
    np.testing.assert_array_equal(a.bond_order_voronoi, b.bond_order_voronoi)


# -- freud (padded box: freud has no open boundaries) ---------------------------------------------

def _freud_system(points):
    import freud  # the test extra installs freud-analysis; a missing one must fail loudly
    centred = points - points.mean(axis=0)
    span = np.ptp(points, axis=0).max()
    box = freud.box.Box.square(3 * span + 10)  # images are farther than any neighbour
    return freud, box, np.column_stack([centred, np.zeros(len(points))])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hex_24_agrees_with_freud(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(20, 40, (500, 2))
    freud, box, pts3 = _freud_system(points)
    hexatic = freud.order.Hexatic(k=6)
    hexatic.compute((box, pts3), neighbors={"num_neighbors": 24, "exclude_ii": True})
    metrics = SwarmStatistics(TANK, m_nearest=24).compute(points)
    # freud works in single precision.
    assert np.allclose(np.abs(metrics.bond_order), np.abs(hexatic.particle_order), atol=1e-4)
    assert metrics.hex == pytest.approx(np.abs(hexatic.particle_order).mean(), abs=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_clusters_agree_with_freud(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(20, 40, (800, 2))
    freud, box, pts3 = _freud_system(points)
    cluster = freud.cluster.Cluster()
    cluster.compute((box, pts3), neighbors={"r_max": 0.6})
    labels = SwarmStatistics(TANK, cluster_radius=0.6).compute(points).cluster_labels
    ours = {frozenset(np.flatnonzero(labels == k)) for k in np.unique(labels)}
    theirs = {frozenset(np.flatnonzero(cluster.cluster_idx == k))
              for k in np.unique(cluster.cluster_idx)}
    assert ours == theirs
    assert max(len(c) for c in ours) > 5  # a configuration with real clusters


# -- tracer and density --------------------------------------------------------------------------

def test_tracer_ratio_is_one_for_a_uniform_tracer():
    rng = np.random.default_rng(6)
    points = rng.uniform(2.2, 87.8, (300, 2))  # in fluid cells (dx = 2.2 m)
    tracer = np.full((41, 41), 0.3)
    tracer[TANK.solid] = 99.0  # walls hold no tracer: never read
    ratio, phi_agents, phi_tank, _ = tracer_ratio(points, tracer, TANK)
    assert ratio == pytest.approx(1.0, abs=1e-12)
    assert phi_agents == pytest.approx(0.3) and phi_tank == pytest.approx(0.3)


def test_tracer_at_agents_is_exact_for_a_linear_field_away_from_walls():
    tank = TANK
    tracer = 0.1 + 0.01 * tank.x_centres[None, :] + 0.002 * tank.y_centres[:, None]
    tracer = np.broadcast_to(tracer, (41, 41)).copy()
    rng = np.random.default_rng(7)
    points = rng.uniform(10, 80, (100, 2))
    expected = 0.1 + 0.01 * points[:, 0] + 0.002 * points[:, 1]
    assert np.allclose(tracer_at(points, tracer, tank), expected, rtol=1e-12)


def test_tracer_ratio_is_undefined_while_the_tank_is_empty():
    metrics = SwarmStatistics(TANK).compute(np.array([[40.0, 40.0], [41.0, 40.0]]),
                                            np.zeros((41, 41)))
    assert np.isnan(metrics.tracer_ratio) and metrics.phi_tank == 0.0


def test_density_map_counts_agents_per_cell_area():
    tank = TankGeometry.walled(10.0, 10)  # dx = 1 m
    points = np.array([[2.5, 3.5], [2.1, 3.9], [7.2, 1.1], [-1.0, 5.0], [np.nan, 1.0]])
    density = density_map(points[np.isfinite(points).all(axis=1)], tank)
    assert density[3, 2] == 2.0 and density[1, 7] == 1.0
    assert density.sum() == 3.0  # the point outside the tank is not counted


# -- bad input ----------------------------------------------------------------------------------------

def test_nan_positions_are_excluded_and_counted():
    rng = np.random.default_rng(8)
    points = rng.uniform(30, 60, (200, 2))
    tracer = rng.uniform(0, 1, (41, 41))
    lost = points.copy()
    lost[::7, 0] = np.nan
    lost[3, 1] = np.inf
    stats = SwarmStatistics(TANK, cluster_radius=1.5)
    with_lost = stats.compute(lost, tracer)
    keep = np.isfinite(lost).all(axis=1)
    only_found = stats.compute(points[keep], tracer)
    assert with_lost.n_missing == (~keep).sum() and with_lost.n_agents == keep.sum()
    for name in ("R", "R_voronoi", "hex", "hex_voronoi", "tracer_ratio", "phi_agents",
                 "mean_cluster_size", "mean_cluster_size_per_agent", "cluster_size_p95"):
        assert getattr(with_lost, name) == pytest.approx(getattr(only_found, name)), name
    assert np.isnan(with_lost.mean_square_distance[~keep]).all()
    assert np.isfinite(with_lost.mean_square_distance[keep]).all()
    assert (with_lost.cluster_labels[~keep] == -1).all()
    assert np.isnan(with_lost.tracer_at_agents[~keep]).all()


@pytest.mark.parametrize("n_agents", [0, 1, 2, 3, 5, 7, 12])
def test_frames_with_fewer_agents_than_n_or_m_give_defined_results(n_agents):
    rng = np.random.default_rng(n_agents)
    points = rng.uniform(30, 60, (n_agents, 2))
    metrics = SwarmStatistics(TANK).compute(points, np.full((41, 41), 0.5))
    values = metrics.scalars()
    if 2 <= n_agents <= 7:
        # Each agent uses all the others: R is the root mean square over all pairs.
        d2 = ((points[:, None] - points[None]) ** 2).sum(-1)
        per_agent = d2.sum(1) / (n_agents - 1)
        assert metrics.R == pytest.approx(np.sqrt(per_agent.mean()))
    if n_agents >= 2:  # Hex_24 uses all the others in every case here
        for name in ("R", "R_voronoi", "hex", "hex_voronoi"):
            assert np.isfinite(values[name]), name
    else:
        assert np.isnan(values["R"]) and np.isnan(values["hex"])
    if n_agents:
        assert values["tracer_ratio"] == pytest.approx(1.0)
    assert values["n_clusters"] == n_agents
    if n_agents:
        assert values["mean_cluster_size"] >= 1.0


def test_collinear_and_coincident_agents_give_finite_measures():
    line = np.column_stack([np.linspace(30, 40, 11), np.full(11, 45.0)])
    metrics = SwarmStatistics(TANK).compute(line)
    assert metrics.R_voronoi == pytest.approx(1.0)  # 1-D Delaunay: the two neighbours, 1 m
    assert metrics.hex_voronoi == pytest.approx(1.0)  # all bonds at 0 or 180 degrees
    twins = np.array([[40.0, 40.0], [40.0, 40.0], [41.0, 40.0], [40.0, 41.3], [42.0, 42.0]])
    values = SwarmStatistics(TANK).compute(twins).scalars()
    assert all(np.isfinite(values[k]) for k in ("R", "R_voronoi", "hex", "hex_voronoi"))


def test_statistics_settings_are_validated():
    with pytest.raises(ValueError, match="cluster_radius"):
        SwarmStatistics(TANK, cluster_radius=0.0)
    with pytest.raises(ValueError, match="shape"):
        FrameNeighbours(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="tank"):
        SwarmStatistics(None).compute(np.zeros((3, 2)), np.zeros((41, 41)))
    with pytest.raises(ValueError, match="neighbours"):
        hexatic_order(FrameNeighbours(np.random.default_rng(0).uniform(0, 9, (50, 2)), 6), 24)


# -- time series ---------------------------------------------------------------------------------------

def test_gaussian_smoothing_window_is_the_kernel_standard_deviation():
    times = np.arange(0, 400, 0.5)
    impulse = np.zeros(times.size)
    impulse[400] = 1.0  # t = 200 s
    # Far from the ends the normaliser is constant, so the response is the kernel itself.
    response = ts.gaussian_smooth(impulse, times, 20.0)
    weights = response / response.sum()
    spread = np.sqrt((weights * (times - 200.0) ** 2).sum())
    assert spread == pytest.approx(20.0, rel=1e-3)


def test_gaussian_smoothing_keeps_constants_and_lines_and_skips_nan():
    times = np.arange(0, 300, 0.5)
    line = 2.0 + 0.01 * times
    smooth = ts.gaussian_smooth(line, times, 20.0)
    middle = (times > 90) & (times < 210)
    assert np.allclose(smooth[middle], line[middle], rtol=1e-9)
    holed = np.full(times.size, 3.0)
    holed[100:140] = np.nan
    assert np.allclose(ts.gaussian_smooth(holed, times, 20.0), 3.0)
    irregular = np.sort(np.random.default_rng(0).uniform(0, 300, 500))
    assert np.allclose(ts.gaussian_smooth(np.full(500, 3.0), irregular, 20.0), 3.0)


def test_irregular_sampling_matches_the_kernel_formula():
    times = np.array([0.0, 1.0, 3.0, 7.0, 8.0])
    values = np.array([1.0, 2.0, np.nan, 4.0, 0.0])
    w = np.exp(-0.5 * ((times[:, None] - times[None, :]) / 2.0) ** 2)
    finite = np.isfinite(values)
    expected = (w[:, finite] @ values[finite]) / w[:, finite].sum(axis=1)
    assert np.allclose(ts.gaussian_smooth(values, times, 2.0), expected)
    uniform = np.arange(0.0, 50.0, 0.5)
    data = np.sin(uniform)
    jittered = uniform + np.r_[0.0, np.full(uniform.size - 1, 1e-3)]  # forces direct sums
    assert np.allclose(ts.gaussian_smooth(data, uniform, 2.0),
                       ts.gaussian_smooth(data, jittered, 2.0), atol=2e-3)


def test_normalisation_by_the_value_near_t_zero():
    times = np.arange(0, 20, 0.5)
    series = np.stack([np.where(times <= 5, 4.0, 2.0), np.where(times <= 5, 0.5, 1.0)])
    series[0, 0] = np.nan
    normalised, reference = ts.normalise_by_initial(series, times, span=5.0)
    assert reference.tolist() == [4.0, 0.5]
    assert normalised[0, -1] == 0.5 and normalised[1, -1] == 2.0


def test_ensemble_mean_spread_and_extremes():
    runs = np.array([[1.0, 2.0, 3.0], [3.0, np.nan, 5.0]])
    mean, spread, count = ts.ensemble(runs)
    assert mean.tolist() == [2.0, 2.0, 4.0] and count.tolist() == [2, 1, 2]
    assert spread[0] == pytest.approx(np.sqrt(2.0)) and np.isnan(spread[1])
    times = np.array([0.0, 1.0, 2.0, 3.0])
    series = np.array([1.0, 0.2, np.nan, 0.5])
    assert ts.extreme(times, series, "min") == (0.2, 1.0)
    assert ts.extreme(times, series, "max") == (1.0, 0.0)
    assert ts.extreme(times, series, "min", window=(2.0, 3.0)) == (0.5, 3.0)
    assert np.isnan(ts.extreme(times, np.full(4, np.nan), "max")[0])


def test_cluster_size_distribution_averaged_over_a_window():
    counts = np.array([[0, 2, 1, 0],  # t = 0: two singles and a pair
                       [0, 0, 0, 1],  # t = 1: one triple
                       [0, 9, 0, 0],  # t = 2: outside the window
                       [0, 0, 0, 0]])  # t = 1.5: no agents, skipped
    times = np.array([0.0, 1.0, 2.0, 1.5])
    rho = ts.windowed_distribution(counts, times, (0.0, 1.5))
    assert rho == pytest.approx([0, 1 / 3, 1 / 6, 1 / 2])
    mean, std = ts.windowed_mean(np.array([1.0, 3.0, 100.0, np.nan]), times, (0.0, 1.5))
    assert (mean, std) == (2.0, 1.0)
    maps = np.stack([np.full((2, 2), 1.0), np.full((2, 2), 3.0), np.full((2, 2), 9.0)])
    assert np.allclose(ts.time_average(maps, np.array([0.0, 1.0, 5.0]), (0.0, 1.0)), 2.0)


def test_the_analysis_library_does_not_import_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import jelly_analysis_node.statistics, jelly_analysis_node.timeseries, "
            "jelly_analysis_node.analyze\n"
            "assert 'rclpy' not in [m for m in sys.modules if sys.modules[m] is not None]")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_the_analysis_states_the_simulators_tank_convention():
    # The analysis restates the walls (the outer ring of cells) to need no simulator.
    from jelly_sim_node import load_config
    from jelly_sim_node.physics.grid import Grid

    for size, cells in ((30.0, 41), (90.0, 41), (12.0, 7)):
        grid = Grid.from_config(load_config(overrides={"tank.size": size, "tank.cells": cells,
                                                       "agents.init_box": size / 2}))
        tank = TankGeometry.walled(size, cells)
        np.testing.assert_array_equal(tank.solid, grid.solid)
        assert tank.dx == grid.dx


def test_frames_beyond_voronoi_max_agents_skip_only_the_voronoi_variants():
    rng = np.random.default_rng(8)
    tank = TankGeometry.walled(30.0, 41)
    small, large = rng.uniform(2, 28, (80, 2)), rng.uniform(2, 28, (200, 2))
    limited = SwarmStatistics(tank, cluster_radius=0.5, voronoi_max_agents=100)
    full = SwarmStatistics(tank, cluster_radius=0.5)
    assert np.isfinite(limited.compute(small).R_voronoi)
    big, reference = limited.compute(large), full.compute(large)
    assert np.isnan(big.R_voronoi) and np.isnan(big.hex_voronoi)
    assert big.R == reference.R and big.hex == reference.hex and np.isfinite(reference.R_voronoi)
