"""`jelly-sim figures`: every paper sweep's --quick variant runs on a loopback LocalCluster and
its figure panels are drawn, non-empty; the panel helpers give known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from matplotlib.image import imread

from jelly_sim_node import figures as fg
from jelly_sim_node import sweep as sw

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = sorted((ROOT / "sweeps").glob("*.yaml"))
EXPECTED = {  # panels each quick variant must yield (the sweep file's figures.panels)
    "exp1_eps_phi0": {"summary", "snapshots", "timeseries", "csd"},
    "exp1_sphi2_dphi": {"summary", "times", "transients", "csd", "snapshots", "timeseries"},
    "exp2_gamma": {"summary", "snapshots", "timeseries", "csd"},
    "exp3_behaviours": {"snapshots", "flow", "density", "timeseries"},
    "exp3_eps_phi0": {"snapshots", "density", "timeseries"},
}


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    """All five --quick sweeps, one LocalCluster: {sweep name: (results.nc, report)}."""
    from distributed import Client, LocalCluster

    out = tmp_path_factory.mktemp("quick")
    done = {}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, env=dict(sw.WORKER_ENV), silence_logs=50,
                      **sw.LOOPBACK_HTTP) as cluster, Client(cluster) as client:
        for path in SWEEPS:  # in turn: HDF5 (netCDF4) is not thread-safe
            sweep = sw.load_sweep(path, quick=True)
            report = sw.run_sweep(sweep, out / sweep.name, client=client, progress=False,
                                  log=lambda _: None)
            done[sweep.name] = (report.results, report)
    return done


def test_every_quick_variant_runs_to_complete_results(quick_results):
    assert set(quick_results) == set(EXPECTED)
    for name, (results, report) in quick_results.items():
        assert report.ok, (name, report.failed)
        with xr.open_dataset(results) as ds:
            assert ds["done"].values.all(), name
            assert ds.attrs["quick"] == 1
            assert np.isfinite(ds["R_min"].values).all(), name


def test_figures_are_written_and_not_blank(quick_results, tmp_path):
    for name, (results, _) in quick_results.items():
        notes: list[str] = []
        written = fg.make_figures(results, tmp_path, log=notes.append, dpi=50)
        panels = {p.stem.removeprefix(f"{name}_quick_") for p in written}
        assert panels == EXPECTED[name], (name, panels, notes)
        table = (tmp_path / f"{name}_quick_table.md").read_text()
        assert table.count("\n| ") == len(xr.open_dataset(results)["point_label"].values.flat) + 1
        for png in written:
            assert png.stat().st_size > 5_000, png
            image = imread(png)
            assert image.shape[0] > 150 and image.shape[1] > 250
            assert image[..., :3].std() > 0.05, f"{png} looks blank"


def test_figures_cli_and_its_errors(quick_results, tmp_path, capsys):
    results, _ = quick_results["exp1_eps_phi0"]
    folder = Path(results).parent
    assert fg.main([str(folder), "--out", str(tmp_path), "--panels", "summary", "csd",
                    "--dpi", "50"]) == 0
    assert capsys.readouterr().out.count("wrote") == 2
    assert fg.main([str(tmp_path / "nothing"), "--out", str(tmp_path)]) == 2
    assert "no such results file" in capsys.readouterr().err
    flowless, _ = quick_results["exp1_sphi2_dphi"]
    assert fg.main([str(flowless), "--out", str(tmp_path), "--panels", "flow"]) == 2
    assert "no flow" in capsys.readouterr().err


def test_summary_marks_gamma_crit_and_selection_falls_back_to_the_nearest(quick_results):
    results, _ = quick_results["exp2_gamma"]
    ds = fg.open_results(results)
    assert fg.hints(ds)["gamma_crit"] is True
    fg.NOTES.clear()
    sub = fg.select(ds, {"gamma": 0.0019})
    assert float(sub["gamma"]) == 0.0016 and "nearest 0.0016" in fg.NOTES[0]
    with pytest.raises(fg.FigureError, match="not in the sweep"):
        fg.select(ds, {"gamma": 0.0019}, strict=True)
    with pytest.raises(fg.FigureError, match="not an axis"):
        fg.select(ds, {"eps": 1})
    cfg = fg.point_config(ds.isel(gamma=0))
    j = fg.tracer_rate(cfg, fg.fluid_area(ds))
    # J = C_phi N Omega / (2 pi A) on grid 2's fluid area (39 x 39 cells of 90/41 m)
    assert j == pytest.approx(0.00031 * 1024 * 7.54 / (2 * np.pi * (39 * 90 / 41) ** 2))


def test_lognormal_fit_recovers_its_parameters():
    sizes = np.arange(1, 200)
    rho = fg.lognormal_curve(sizes, 0.3, 0.45)
    mu, sigma, amplitude = fg.lognormal_fit(sizes, rho)
    assert (mu, sigma) == pytest.approx((0.3, 0.45), rel=1e-6)
    np.testing.assert_allclose(fg.lognormal_curve(sizes, mu, sigma, amplitude), rho,
                               rtol=1e-6)
    mu, sigma, _ = fg.lognormal_fit(np.array([1, 2]), np.array([0.9, 0.1]))  # moments
    assert mu == pytest.approx(0.1 * np.log(2)) and sigma > 0


def test_abs_vorticity_of_solid_body_rotation_is_twice_the_rate():
    n, dx, omega = 21, 0.5, 0.01
    centre = (np.arange(n) + 0.5) * dx
    x, y = np.meshgrid(centre, centre)
    c = 10.5 * dx / 2 + 0.0
    u, v = -omega * (y - c), omega * (x - c)
    solid = np.zeros((n, n), dtype=bool)
    solid[0], solid[-1], solid[:, 0], solid[:, -1] = True, True, True, True
    vort = fg.abs_vorticity(u, v, solid, dx)
    assert np.isnan(vort[solid]).all()
    np.testing.assert_allclose(vort[3:-3, 3:-3], 2 * omega)
