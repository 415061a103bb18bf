"""The cluster-size distribution as a discrete log-normal: the maximum-likelihood fit recovers
known parameters from samples per cluster and per agent, the bootstrap over runs covers the
truth, the 95 % readings on hand-checkable distributions, and `jelly-sim csd-fit` on a metrics
file and on a tiny sweep, with its bad input."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import xarray as xr
from paths import REPO
from test_analyze_cli import swarm, write_run

from jelly_analysis_node.analyze import analyze_runs, write_metrics
from jelly_analysis_node.statistics import size_distribution as sd
from jelly_sim_node.apps.cli import main

K_MAX = 1024


@pytest.mark.parametrize("mu, sigma", [(0.3, 0.45), (1.2, 0.8), (-0.5, 1.0)])
def test_the_fit_recovers_a_known_lognormal_from_sampled_cluster_sizes(mu, sigma):
    """20000 clusters: the standard errors are ~ sigma / sqrt(n) ~ 0.005, so 0.03 is 6 of
    them."""
    counts = sd.sample_sizes(mu, sigma, K_MAX, 20_000, np.random.default_rng(3))
    fit = sd.fit_lognormal(counts, K_MAX)
    assert fit.mu == pytest.approx(mu, abs=0.03) and fit.sigma == pytest.approx(sigma, abs=0.03)
    assert not fit.at_bound
    assert (fit.mu_log10, fit.sigma_log10) == pytest.approx((fit.mu / np.log(10),
                                                            fit.sigma / np.log(10)))
    # the fractions give the same estimate as the counts
    assert sd.fit_lognormal(counts / counts.sum(), K_MAX).mu == pytest.approx(fit.mu, abs=1e-5)
    log_k = np.log(np.arange(1, K_MAX + 1))
    naive = counts @ log_k / counts.sum()
    if mu < 0.5:
        # the moments of ln K miss the part of the log-normal below K = 1; the fit does not
        assert abs(fit.mu - mu) < abs(naive - mu) / 3


def test_the_agent_weighting_of_a_lognormal_is_the_lognormal_shifted_by_sigma_squared():
    """K P(K) for P log-normal (mu, sigma) is log-normal (mu + sigma^2, sigma): the per-agent
    fit of a per-cluster sample recovers it, and so does the fit of agents drawn directly."""
    mu, sigma = 0.3, 0.45
    counts = sd.sample_sizes(mu, sigma, K_MAX, 40_000, np.random.default_rng(5))
    row = dict(zip(sd.SUMMARY, sd.summarise(counts / counts.sum(), "agent", K_MAX)))
    assert row["mu"] == pytest.approx(mu + sigma ** 2, abs=0.03)
    assert row["sigma"] == pytest.approx(sigma, abs=0.03)
    k = np.arange(1, K_MAX + 1)
    assert row["mean_size"] == pytest.approx((counts * k) @ k / (counts @ k))  # sum K^2 / sum K
    agents = np.random.default_rng(6).choice(k, size=40_000,
                                             p=sd.agent_weighted(sd.lognormal_pmf(mu, sigma,
                                                                                  K_MAX)))
    fit = sd.fit_lognormal(np.bincount(agents, minlength=K_MAX + 1)[1:], K_MAX)
    assert (fit.mu, fit.sigma) == pytest.approx((mu + sigma ** 2, sigma), abs=0.03)
    cluster_row = dict(zip(sd.SUMMARY, sd.summarise(counts / counts.sum(), "cluster", K_MAX)))
    assert cluster_row["mean_size"] == pytest.approx(counts @ k / counts.sum())


@pytest.mark.parametrize("weighting", sd.WEIGHTINGS)
def test_the_bootstrap_over_runs_covers_the_truth_and_excludes_a_shifted_one(weighting):
    """16 runs of 400 clusters each: the 95 % interval of mu and sigma holds the truth, is
    a few standard errors wide and leaves out a truth shifted by 0.1."""
    mu, sigma, k_max = 0.3, 0.45, 256
    rng = np.random.default_rng(8)
    runs = np.array([sd.sample_sizes(mu, sigma, k_max, 400, rng) / 400 for _ in range(16)])
    truth = (mu + sigma ** 2 if weighting == "agent" else mu, sigma)

    def statistic(rho):
        fit = sd.fit_lognormal(sd.weighted(rho, weighting), k_max)
        return np.array([fit.mu, fit.sigma])

    low, high = sd.bootstrap_runs(runs, np.ones(16), statistic, n_boot=150, seed=2)
    assert (low <= truth).all() and (truth <= high).all()
    assert (high - low < 0.1).all() and (high - low > 0.005).all()
    assert ((np.array(truth) + 0.1 > high) | (np.array(truth) + 0.1 < low)).all()
    one_run = sd.bootstrap_runs(runs[:1], np.ones(1), statistic, n_boot=10)
    assert np.isnan(one_run[0]).all()


def test_the_95_percent_readings_on_hand_checkable_distributions():
    # 96 % solitary agents and 4 % clusters of 4: the 95th percentile is K = 1, while the top
    # 5 % of the clusters are the 4 % of size 4 and 1 % of size 1: mean (0.16 + 0.01) / 0.05
    rho = np.array([0.96, 0.0, 0.0, 0.04])
    assert sd.percentile_size(rho) == 1
    assert sd.tail_mean_size(rho) == pytest.approx(3.4)
    # 90 % at 1 and 10 % at 5: both readings give 5; counts work as well as fractions
    assert sd.percentile_size(np.array([9, 0, 0, 0, 1])) == 5
    assert sd.tail_mean_size(np.array([9, 0, 0, 0, 1])) == pytest.approx(5.0)
    # exactly 95 % at or below K = 2 (a boundary the rounding must not move)
    assert sd.percentile_size(np.array([0.5, 0.45, 0.05])) == 2
    assert sd.tail_mean_size(np.array([0.5, 0.45, 0.05])) == pytest.approx(3.0)
    assert np.isnan(sd.tail_mean_size(np.zeros(3))) and np.isnan(sd.percentile_size(np.zeros(3)))


def test_the_fit_refuses_what_is_no_distribution():
    with pytest.raises(sd.SizeDistributionError, match="all zero"):
        sd.fit_lognormal(np.zeros(5))
    with pytest.raises(sd.SizeDistributionError, match="size 6 exceeds K_max = 4"):
        sd.fit_lognormal(np.array([1, 0, 0, 0, 0, 1.0]), 4)
    with pytest.raises(sd.SizeDistributionError, match="finite and >= 0"):
        sd.fit_lognormal(np.array([1, -1.0]))
    assert sd.fit_lognormal(np.array([5.0]), 100).at_bound  # solitary agents alone


# -- jelly-sim csd-fit ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def metrics_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("csd_metrics")
    runs = [write_run(folder / f"run{k}.nc", *swarm(k)) for k in range(4)]
    # uniform agents with about one neighbour within R_c: mostly small clusters
    metrics = analyze_runs(runs, cluster_radius=1.0, csd_window=(10.0, 39.5))
    return write_metrics(metrics, folder / "metrics.nc")


def test_csd_fit_on_a_metrics_file_prints_the_table_and_writes_the_fit(metrics_file, tmp_path,
                                                                       capsys):
    out = tmp_path / "fit.json"
    assert main(["csd-fit", str(metrics_file), "--json", str(out), "--bootstrap", "40"]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0].startswith("| point | window | weighting |")
    assert len(table.splitlines()) == 2 + 2  # header, rule, one row per weighting
    rows = json.loads(out.read_text())["rows"]
    with xr.open_dataset(metrics_file) as ds:
        rho = np.nan_to_num(ds["csd"].values)
        n_agents = int(ds["n_agents"].max())
    fit = sd.fit_lognormal(rho, n_agents)
    cluster = next(r for r in rows if r["weighting"] == "cluster")
    assert (cluster["mu"], cluster["sigma"]) == pytest.approx((fit.mu, fit.sigma), abs=1e-4)
    assert cluster["mean_size"] == pytest.approx(rho @ np.arange(1, rho.size + 1))
    assert cluster["k_max"] == n_agents == 64 and cluster["runs"] == 4
    for row in rows:
        low, high = row["mu_interval"]
        assert low <= row["mu"] <= high and low < high
        assert row["k95"] <= row["tail_mean_95"] or row["k95"] == pytest.approx(
            row["tail_mean_95"])
    agent = next(r for r in rows if r["weighting"] == "agent")
    assert agent["mean_size"] > cluster["mean_size"]


TINY = {
    "name": "csd_tiny",
    "base": str(REPO / "config" / "grid1_quiescent.yaml"),
    "set": {"agents.n": 48, "agents.init_box": 10.0},
    "grid": {"eps_phi0": [0.64]},
    "runs": 3,
    "duration": 6.0,
    "analysis": {"csd_window": [2, 6], "windows": {"onset": [0, 2]}},
}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """The tiny sweep's tasks run in this process (no dask) and gathered: its folder."""
    from jelly_sim_node.apps import sweep as sw
    from jelly_sim_node.apps.sweep.aggregate import aggregate
    from jelly_sim_node.apps.sweep.cluster import _prepare_out
    from jelly_sim_node.apps.sweep.tasks import run_task

    out = tmp_path_factory.mktemp("csd_sweep")
    sweep = sw.parse_sweep(copy.deepcopy(TINY))
    tasks = sweep.tasks(out)
    _prepare_out(sweep, out, tasks)
    for task in tasks:
        run_task(task)
    aggregate(sweep, out)
    return out


def test_csd_fit_on_a_sweep_fits_every_window_from_the_task_files(tiny_sweep, tmp_path,
                                                                  capsys):
    out = tmp_path / "fit.json"
    assert main(["csd-fit", str(tiny_sweep / "results.nc"), "--json", str(out),
                 "--bootstrap", "30", "--select", "eps_phi0=0.64"]) == 0
    table = capsys.readouterr().out
    assert "| eps_phi0=0.64 | onset 0-2 s | cluster | 3 |" in table
    rows = json.loads(out.read_text())["rows"]
    assert {(r["window"], r["weighting"]) for r in rows} == {
        (w, g) for w in ("clustering", "onset") for g in sd.WEIGHTINGS}
    with xr.open_dataset(tiny_sweep / "results.nc") as ds:
        for name, var in (("clustering", "csd"), ("onset", "csd_onset")):
            rho = np.nan_to_num(ds[var].isel(eps_phi0=0).values)
            row = next(r for r in rows if r["window"] == name and r["weighting"] == "cluster")
            # the per-run distributions pooled from the task files are the sweep's csd
            assert row["mean_size"] == pytest.approx(rho @ np.arange(1, rho.size + 1),
                                                     rel=1e-9)
            assert row["mu"] == pytest.approx(sd.fit_lognormal(rho, 48).mu, abs=1e-4)
            assert row["mu_interval"][0] is not None
    assert main(["csd-fit", str(tiny_sweep), "--window", "onset", "--bootstrap", "0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and all("onset" in line for line in lines[2:])
    assert "[" not in lines[2]  # no intervals without resamples


def test_csd_fit_on_a_results_file_alone_has_intervals_in_the_csd_window_only(tiny_sweep,
                                                                              tmp_path,
                                                                              capsys):
    """Without the task files (results.nc copied away) the CSD window's runs come from
    csd_run and give the same fit; the named window is pooled, with no interval."""
    alone = tmp_path / "results.nc"
    alone.write_bytes((tiny_sweep / "results.nc").read_bytes())
    out = tmp_path / "fit.json"
    assert main(["csd-fit", str(tmp_path), "--json", str(out), "--bootstrap", "20"]) == 0
    rows = {(r["window"], r["weighting"]): r for r in json.loads(out.read_text())["rows"]}
    capsys.readouterr()
    assert main(["csd-fit", str(tiny_sweep), "--json", str(tmp_path / "tasks.json"),
                 "--bootstrap", "20"]) == 0
    from_tasks = {(r["window"], r["weighting"]): r
                  for r in json.loads((tmp_path / "tasks.json").read_text())["rows"]}
    for key, row in rows.items():
        assert row["mu"] == pytest.approx(from_tasks[key]["mu"], abs=1e-4)
        assert (row["mu_interval"][0] is None) == (key[0] == "onset")
        assert row["runs"] == (1 if key[0] == "onset" else 3)


def test_the_csd_panel_draws_the_maximum_likelihood_fit(tiny_sweep, tmp_path):
    from jelly_analysis_node.figures.panels import make_figures

    written = make_figures(tiny_sweep, tmp_path, ["csd"], dpi=40, log=lambda _: None)
    assert [p.name for p in written] == ["csd_tiny_csd.png"]


@pytest.mark.parametrize("args, words", [
    (["/nonexistent/results.nc"], "no such results or metrics file"),
    (["{sweep}", "--window", "middle"], "--window middle: not a window"),
    (["{sweep}", "--select", "gamma=1"], "'gamma' is not an axis"),
    (["{sweep}", "--select", "eps_phi0"], "expected AXIS=VALUE"),
    (["{sweep}", "--select", "eps_phi0=0.3"], "--select eps_phi0=0.3: not a value"),
    (["{sweep}", "--select", "eps_phi0=high"], "--select eps_phi0=high: not a number"),
    (["{sweep}", "--bootstrap", "-1"], "--bootstrap -1"),
    (["{sweep}", "--level", "2"], "--level 2"),
    (["{text}"], "not a readable NetCDF file"),
    (["{run}"], "neither sweep results nor a metrics file"),
    (["{sweep}", "--json", "{text}"], "exists; pass --overwrite"),
])
def test_csd_fit_bad_input_is_one_line_naming_the_culprit(args, words, tiny_sweep, tmp_path,
                                                          capsys):
    text = tmp_path / "notes.nc"
    text.write_text("not netcdf")
    times = np.arange(0.0, 2.0, 0.5)
    run = write_run(tmp_path / "run.nc", *swarm(1, n=8, times=times), times=times)
    args = [a.format(sweep=tiny_sweep, text=text, run=run) for a in args]
    assert main(["csd-fit", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err
