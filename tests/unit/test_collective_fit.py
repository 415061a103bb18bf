"""The collective fit (twin.fit.collective): ABC-SMC on dask recovers a known tracer coupling,
its sampling is reproducible whatever the cluster, its summaries measure what they claim, and
bad priors are refused with one line naming the key.

The recovery test is fair in this sense: the observed tracks come from the simulator with a
known eps_phi0 and a seed no fit simulation uses, and the fit knows only their summaries and
a uniform prior over the paper's whole range (0 to 0.64 rad/s). Grid 1 is kept as it is
(30 m tank, 41 cells, C_phi, R_s, D_phi, S_phi2 of Table 1); only the 64 agents start in a
3 m square, as a bloom would, instead of the 28 m one. From the 28 m start 64 agents leave
the tank's mean tracer at 0.04 after 60 s, below the response threshold S_phi2 = 0.17, so a
short run carries no trace of eps_phi0 (its summaries are the same at 0 and 0.64); in the
bloom the tracer under the swarm passes S_phi2 within seconds and the coupling holds the
agents together against their dispersal, by an amount that grows with eps_phi0.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from jelly_analysis_node.tracking.tracks import QAReport, Tracks
from jelly_sim_node import params
from jelly_sim_node.twin.fit import collective as co
from jelly_sim_node.twin.fit.collective_model import SUMMARY_WINDOWS, swarm_summaries, tank_of
from jelly_sim_node.twin.fit.twin_runs import simulate_tracks

TRUE_EPS_PHI0 = 0.1  # rad/s, where the summaries change fastest with it
FPS, DURATION = 2.0, 60.0


def bloom(config_dir, n: int = 64) -> params.Config:
    return params.load_config(config_dir / "grid1_quiescent.yaml",
                              {"agents.n": n, "agents.init_box": 3.0})


@pytest.fixture(scope="module")
def scheduler():
    """One loopback LocalCluster of two workers for the module (workers are slow to start)."""
    from jelly_sim_node.dask_cluster import local_cluster

    with local_cluster(2) as cluster:
        yield cluster.scheduler_address


# -- recovery ---------------------------------------------------------------------------------


def test_abc_recovers_the_tracer_coupling_of_a_known_swarm(config_dir, scheduler, tmp_path):
    base = bloom(config_dir)
    truth = base.updated({"signaling.eps_phi0": TRUE_EPS_PHI0})
    observed = co.summaries_of(simulate_tracks(truth, FPS, DURATION, seed=2**40 + 7), base)
    prior = (0.0, 0.64)
    fit = co.infer_collective(observed, base, {"eps_phi0": prior}, fps=FPS, duration=DURATION,
                              population_size=50, generations=4, seed=1, scheduler=scheduler)
    est = fit.estimates["signaling.eps_phi0"]
    assert est.low <= TRUE_EPS_PHI0 <= est.high, est
    assert (est.high - est.low) * 3 <= prior[1] - prior[0], est
    assert est.low <= est.median <= est.high
    # the diagnostics describe the run that produced the estimate
    assert fit.generations == 4 and fit.epsilons[-1] < fit.epsilons[0]
    assert fit.simulations.sum() + fit.calibration_simulations == fit.total_simulations
    assert np.allclose(fit.acceptance_rates, 50 / fit.simulations)
    assert fit.samples.shape == (50, 1) and math.isclose(fit.weights.sum(), 1.0)
    assert ((fit.samples >= prior[0]) & (fit.samples <= prior[1])).all()
    ds = fit.to_dataset()
    ds.to_netcdf(tmp_path / "fit.nc")
    assert ds["posterior_interval"].sel(parameter="signaling.eps_phi0").values.tolist() == [
        est.low, est.high]
    assert ds.attrs["total_simulations"] == fit.total_simulations
    assert list(ds["summary"].values) == list(observed)


def test_the_same_seed_gives_the_same_posterior_on_another_cluster(config_dir, scheduler):
    """Two and one worker(s), tasks finishing in a different order: the same populations."""
    base = bloom(config_dir, n=16)
    observed = co.summaries_of(simulate_tracks(base, FPS, 4.0, seed=99), base)
    settings = {"fps": FPS, "duration": 4.0, "population_size": 12, "generations": 2}
    priors = {"eps_phi0": (0.0, 0.64), "s_phi2": (0.0, 0.5)}
    a = co.infer_collective(observed, base, priors, seed=5, scheduler=scheduler, **settings)
    b = co.infer_collective(observed, base, priors, seed=5, workers=1, **settings)
    c = co.infer_collective(observed, base, priors, seed=6, scheduler=scheduler, **settings)
    assert a.keys == ("signaling.eps_phi0", "signaling.s_phi2")
    assert np.array_equal(a.samples, b.samples) and np.array_equal(a.weights, b.weights)
    assert np.array_equal(a.epsilons, b.epsilons)
    assert np.array_equal(a.simulations, b.simulations)
    assert not np.array_equal(a.samples, c.samples)


def test_summaries_that_do_not_match_the_observed_ones_are_refused(config_dir, scheduler):
    base = bloom(config_dir, n=16)
    observed = co.summaries_of(simulate_tracks(base, FPS, 4.0, seed=1), base)
    observed["speed"] = 1.0
    del observed["R_0"]
    with pytest.raises(ValueError, match="observed only: speed; simulated only: R_0"):
        co.infer_collective(observed, base, fps=FPS, duration=4.0, population_size=4,
                            generations=1, scheduler=scheduler)


def test_a_fit_whose_first_generation_accepts_too_little_says_so(config_dir, scheduler):
    base = bloom(config_dir, n=16)
    observed = co.summaries_of(simulate_tracks(base, FPS, 4.0, seed=1), base)
    with pytest.raises(RuntimeError, match="stopped before its first generation"):
        co.infer_collective(observed, base, fps=FPS, duration=4.0, population_size=8,
                            generations=2, min_acceptance_rate=0.95, scheduler=scheduler)


# -- summaries --------------------------------------------------------------------------------


def lattice_tracks(spacing: float, side: int, velocity: tuple[float, float],
                   frames: int = 61, fps: float = 2.0, origin: float = 10.0) -> Tracks:
    """A square lattice of side x side agents translating rigidly."""
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)
    start = origin + spacing * grid.astype(float)
    time = np.arange(frames) / fps
    positions = start[None] + time[:, None, None] * np.asarray(velocity)
    index = np.arange(frames)
    return Tracks(frames=index, time=time, ids=np.arange(len(start)), positions=positions,
                  fps=fps, units="m", format="simulation", source="lattice",
                  qa=QAReport("lattice", "simulation"))


def test_summaries_of_a_translating_lattice(config_dir):
    """Nearest distance = the spacing, one cluster of all agents (spacing < R_c = 0.5 m) and
    polarisation 1 in every window; R of the 6 nearest lies between the spacing and its
    diagonal."""
    spacing, side = 0.3, 8
    out = swarm_summaries(lattice_tracks(spacing, side, (0.05, 0.02)),
                          tank_of(bloom(config_dir)))
    assert len(out) == 6 * SUMMARY_WINDOWS
    for w in range(SUMMARY_WINDOWS):
        assert out[f"nearest_neighbour_distance_{w}"] == pytest.approx(spacing)
        assert out[f"cluster_size_{w}"] == pytest.approx(side * side)
        assert out[f"polarisation_{w}"] == pytest.approx(1.0)
        assert spacing < out[f"R_{w}"] < spacing * math.sqrt(2)


def test_the_density_area_is_the_area_of_the_occupied_cells(config_dir):
    """Agents at rest in one grid cell cover one cell's area; two equal groups in two cells
    cover two cells (``density_area`` is the participation area of the density map)."""
    tank = tank_of(bloom(config_dir))
    dx = tank.dx
    one = lattice_tracks(0.05, 4, (0.0, 0.0), origin=10 * dx + 0.2)
    assert swarm_summaries(one, tank)["density_area_1"] == pytest.approx(dx * dx)
    other = lattice_tracks(0.05, 4, (0.0, 0.0), origin=20 * dx + 0.2)
    two = replace(one, ids=np.arange(32),
                  positions=np.concatenate([one.positions, other.positions], axis=1))
    out = swarm_summaries(two, tank)
    assert out["density_area_0"] == pytest.approx(2 * dx * dx)
    assert out["cluster_size_0"] == pytest.approx(16)  # two clusters of 16
    assert math.isnan(out["polarisation_0"])  # no agent moves: no heading


def test_summaries_leave_lost_tracks_out(config_dir):
    tracks = lattice_tracks(0.3, 6, (0.05, 0.0))
    tracks.positions[:, 0] = np.nan  # one agent lost throughout
    out = swarm_summaries(tracks, tank_of(bloom(config_dir)))
    assert out["cluster_size_0"] == pytest.approx(35)
    assert out["nearest_neighbour_distance_2"] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="two or more frames"):
        swarm_summaries(lattice_tracks(0.3, 6, (0.0, 0.0), frames=1),
                        tank_of(bloom(config_dir)))


# -- estimates and bad input ------------------------------------------------------------------


def test_estimates_are_weighted_quantiles_of_the_last_generation():
    x = np.linspace(0.0, 1.0, 1001)
    weights = np.where(x < 0.5, 0.0, 1.0)
    fit = co.CollectiveFit(keys=("signaling.eps_phi0",), prior={"signaling.eps_phi0": (0, 1)},
                           samples=x[:, None], weights=weights / weights.sum(),
                           observed={"R_0": 1.0}, epsilons=np.array([1.0]),
                           acceptance_rates=np.array([0.5]), simulations=np.array([10]),
                           calibration_simulations=5, discarded_simulations=0, wall_s=1.0)
    est = fit.estimates["signaling.eps_phi0"]
    assert est.median == pytest.approx(0.75, abs=2e-3)
    assert est.mean == pytest.approx(0.75, abs=2e-3)
    assert est.interval == pytest.approx((0.525, 0.975), abs=2e-3)
    assert fit.total_simulations == 15


@pytest.mark.parametrize("priors, message", [
    ({"eps_phi": (0.0, 1.0)}, r"prior eps_phi: unknown config key 'eps_phi'; did you mean"),
    ({"eps_phi0": (0.3, 0.3)}, r"prior signaling.eps_phi0 = 0.3:0.3: empty or inverted"),
    ({"eps_phi0": (0.5, 0.1)}, r"prior signaling.eps_phi0 = 0.5:0.1: empty or inverted"),
    ({"eps_phi0": (0.0, math.inf)}, r"empty or inverted range"),
    ({"s_phi2": (0.0, 0.7)}, (r"prior signaling.s_phi2 = 0:0.7 leaves the validated range "
                              r"\(allowed: 0 <= s_phi2 <= 0.5")),
    ({"eps_phi0": (-0.1, 0.5)}, r"leaves the validated range \(allowed: 0 <= eps_phi0"),
    ({"n": (10.0, 100.0)}, r"prior agents.n: not a float model coefficient"),
    ({"run.dt": (0.001, 0.01)}, r"prior run.dt: not a float model coefficient"),
    ({"d_phi": (0.0, 20.0)}, (r"prior tracer.d_phi = 0:20: at 20 the base config is "
                              r"invalid: tracer.d_phi \* run.dt / dx\^2")),
    ({}, r"no parameter to infer"),
])
def test_bad_priors_are_refused_naming_the_key(priors, message):
    with pytest.raises(ValueError, match=message) as err:
        co.prior_ranges(priors, params.Config())
    assert "\n" not in str(err.value)


def test_parse_infer_reads_key_lo_hi():
    assert co.parse_infer(["eps_phi0=0:0.64", "signaling.s_phi2=0.01:0.3"]) == {
        "signaling.eps_phi0": (0.0, 0.64), "signaling.s_phi2": (0.01, 0.3)}
    for bad in ("eps_phi0", "eps_phi0=0.1", "eps_phi0=a:b"):
        with pytest.raises(ValueError, match=f"--infer '{bad}': expected KEY=LO:HI"):
            co.parse_infer([bad])
    with pytest.raises(ValueError, match="--infer 'epsphi0=0:1': unknown config key"):
        co.parse_infer(["epsphi0=0:1"])


def test_bad_settings_are_refused_before_any_simulation():
    observed = {"R_0": 1.0}
    with pytest.raises(ValueError, match="frame interval 1/fps"):
        co.infer_collective(observed, params.Config(), fps=3.0, duration=10.0)
    with pytest.raises(ValueError, match="population_size = 1 is out of range"):
        co.infer_collective(observed, params.Config(), fps=2.0, duration=10.0,
                            population_size=1)
    with pytest.raises(ValueError, match="observed summary R_0 = nan: not finite"):
        co.infer_collective({"R_0": math.nan}, params.Config(), fps=2.0, duration=10.0)
