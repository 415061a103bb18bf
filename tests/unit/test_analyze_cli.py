"""`jelly-sim analyze` / `jelly-sim plot`: run files in the `jelly-sim run` layout -> METRICS.nc
-> PNG, with known answers carried through the whole pipeline."""

from __future__ import annotations

import argparse
import json

import netCDF4
import numpy as np
import pytest
import xarray as xr

from jelly_analysis_node.analyze import PAPER_SERIES, analyze_runs
from jelly_analysis_node.run_files import RunFileError, run_dataset
from jelly_sim_node.apps.analysis_commands import register_cli
from jelly_sim_node.apps.cli import main

SIZE, CELLS = 30.0, 41
TIMES = np.arange(0.0, 40.0, 0.5)  # 80 frames


def swarm(seed, n=64, times=TIMES, contract=0.0):
    """Agents uniform in the middle of the tank, drawn in by ``contract`` over the run."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(8, 22, (times.size, n))
    y = rng.uniform(8, 22, (times.size, n))
    shrink = 1 - contract * times[:, None] / times[-1]
    return 15 + (x - 15) * shrink, 15 + (y - 15) * shrink


def write_run(path, x, y, times=TIMES, tracer=True, drop=()):
    uniform = np.full((times.size, CELLS, CELLS), 0.2, dtype=np.float32) if tracer else None
    ds = run_dataset(x, y, times, size=SIZE, cells=CELLS, tracer=uniform, seed=7)
    ds = ds.drop_vars(list(drop))
    ds.to_netcdf(path)
    return path


def test_analyze_writes_every_named_series_with_units_per_run_and_ensemble(tmp_path, capsys):
    runs = [write_run(tmp_path / f"run{k}.nc", *swarm(k)) for k in range(2)]
    out = tmp_path / "metrics.nc"
    assert main(["analyze", *map(str, runs), "--rc", "0.8", "--window", "5", "30",
                 "--out", str(out)]) == 0
    assert "R_min" in capsys.readouterr().out
    with xr.open_dataset(out) as m:
        assert m.sizes["run"] == 2 and m.sizes["time"] == TIMES.size
        for name in PAPER_SERIES:
            for variant in ("", "_run", "_std", "_smooth", "_smooth_std"):
                assert f"{name}{variant}" in m, f"{name}{variant}"
            assert "units" in m[name].attrs
        assert m["R"].attrs["units"] == "m" and m["R_smooth"].attrs["normalised"] == 1
        assert np.allclose(m["R"], m["R_run"].mean("run"))
        assert np.allclose(m["tracer_ratio"], 1.0)  # uniform tracer
        for name in ("R_min", "tau_R", "hex_max", "tau_hex", "tracer_ratio_max",
                     "tau_tracer_ratio", "R_voronoi_max", "hex_voronoi_max",
                     "mean_cluster_size_window", "cluster_size_p95_window", "csd",
                     "density", "n_missing"):
            assert name in m and "units" in m[name].attrs, name
        assert m.attrs["cluster_radius"] == 0.8
        assert m["csd"].sum() == pytest.approx(1.0)
        assert m["tau_R"].attrs["units"] == "s"
        # The density map holds every agent once per frame on average.
        dx = SIZE / CELLS
        assert float(m["density"].sum()) * dx * dx == pytest.approx(64.0)


def test_known_answers_survive_the_pipeline(tmp_path):
    """A frozen configuration: normalised R and Hex stay 1 and the clusters are known."""
    frame = np.array([[10.0, 10.0], [10.3, 10.0], [10.6, 10.0],  # a cluster of 3
                      [20.0, 20.0], [20.3, 20.0],  # a pair
                      [5.0, 25.0], [25.0, 5.0], [15.0, 15.0]])  # three alone
    x = np.tile(frame[:, 0], (TIMES.size, 1))
    y = np.tile(frame[:, 1], (TIMES.size, 1))
    out = tmp_path / "m.nc"
    assert main(["analyze", str(write_run(tmp_path / "r.nc", x, y)), "--rc", "0.5",
                 "--out", str(out), "--quiet"]) == 0
    with xr.open_dataset(out) as m:
        assert np.allclose(m["R_smooth"], 1.0) and np.allclose(m["hex_smooth"], 1.0)
        assert np.allclose(m["mean_cluster_size"], 8 / 5)
        assert np.allclose(m["mean_cluster_size_per_agent"], (9 + 4 + 3) / 8)
        assert np.allclose(m["cluster_size_p95"], 3)
        assert m["csd"].values[:3] == pytest.approx([3 / 5, 1 / 5, 1 / 5])
        assert float(m["mean_cluster_size_window"]) == pytest.approx(8 / 5)


def test_time_resolved_csd_averages_to_the_windowed_csd(tmp_path):
    """rho_c(K, t) in bins of 3 frames (1.5 s, about 300 s / 200): its sample-weighted mean
    over the bins that tile a window is that window's csd (same per-cluster normalisation)."""
    times = np.arange(0.0, 300.0, 0.5)
    runs = [write_run(tmp_path / f"run{k}.nc", *swarm(k, times=times, contract=0.6),
                      times=times) for k in range(2)]
    out = tmp_path / "metrics.nc"
    # bins start 0.25 s before the frames 0, 1.5, 3, ...: 30 s is the first frame of a bin,
    # 100 s the last frame of one
    assert main(["analyze", *map(str, runs), "--rc", "0.8", "--window", "30", "100",
                 "--out", str(out), "--quiet"]) == 0
    with xr.open_dataset(out) as m:
        rho, samples = m["csd_over_time"], m["csd_time_samples"]
        assert rho.dims == ("csd_time", "cluster_size") and rho.attrs["units"] == "1"
        assert m["csd_time"].attrs["units"] == "s"
        assert m["csd_time"].attrs["bin_width"] == pytest.approx(1.5)
        assert m.sizes["csd_time"] == 200 and (samples.values == 6).all()  # 3 frames, 2 runs
        np.testing.assert_allclose(rho.sum("cluster_size"), 1.0, rtol=1e-12)
        inside = (m["csd_time"] >= 30) & (m["csd_time"] <= 100)
        assert int(samples[inside].sum()) == 2 * 141  # frames 30, 30.5, ..., 100 of 2 runs
        window_mean = (rho * samples)[inside].sum("csd_time") / samples[inside].sum()
        np.testing.assert_allclose(window_mean, m["csd"], rtol=1e-12, atol=1e-15)
        assert not np.allclose(rho[inside].values, m["csd"].values)  # the CSD does vary


def test_nan_positions_are_counted_per_frame_not_propagated(tmp_path):
    x, y = swarm(3)
    x[10, :5] = np.nan
    y[11, 7] = np.nan
    out = tmp_path / "m.nc"
    assert main(["analyze", str(write_run(tmp_path / "r.nc", x, y)), "--out", str(out),
                 "--quiet"]) == 0
    with xr.open_dataset(out) as m:
        missing = m["n_missing_run"].values[0]
        assert missing[10] == 5 and missing[11] == 1 and missing.sum() == 6
        assert m["n_agents_run"].values[0, 10] == 59
        assert np.isfinite(m["R_run"].values).all() and np.isfinite(m["hex_run"].values).all()


def test_runs_of_different_lengths_form_one_ensemble(tmp_path):
    short = TIMES[:50]
    a = write_run(tmp_path / "a.nc", *swarm(1))
    b = write_run(tmp_path / "b.nc", *swarm(2, times=short), times=short)
    m = analyze_runs([a, b], cluster_radius=0.8, csd_window=(0.0, 40.0))
    r_run = m["R_run"].values
    assert np.isnan(r_run[1, 50:]).all()
    limited = analyze_runs([a, b], cluster_radius=0.8, extremes_window=(10.0, 20.0))
    assert 10.0 <= float(limited["tau_R"]) <= 20.0
    assert 10.0 <= float(limited["tau_hex_run"][1]) <= 20.0
    assert np.allclose(m["R"].values[50:], r_run[0, 50:])
    assert np.allclose(m["R"].values[:50], r_run[:, :50].mean(axis=0))


def test_a_run_file_lacking_a_variable_gets_an_error_that_names_it(tmp_path, capsys):
    no_tracer = write_run(tmp_path / "a.nc", *swarm(1), tracer=False)
    with pytest.raises(RunFileError, match="'tracer'"):
        analyze_runs([no_tracer])
    assert main(["analyze", str(no_tracer), "--out", str(tmp_path / "m.nc")]) == 2
    assert "'tracer'" in capsys.readouterr().err
    no_y = write_run(tmp_path / "b.nc", *swarm(1), drop=("y",))
    with pytest.raises(RunFileError, match="'y'"):
        analyze_runs([no_y])
    with pytest.raises(RunFileError, match="no such run file"):
        analyze_runs([tmp_path / "absent.nc"])


def test_positions_only_analyses_tracked_footage_without_tracer_or_walls(tmp_path):
    path = write_run(tmp_path / "tracks.nc", *swarm(4), tracer=False, drop=("solid",))
    m = analyze_runs([path], positions_only=True, cluster_radius=0.8)
    assert np.isfinite(m["R"].values).all()
    assert np.isnan(m["tracer_ratio"].values).all()


def test_reads_a_file_written_with_netcdf4_in_the_simulation_layout(tmp_path):
    """The simulation writes with netCDF4 directly (agent x/y beside cell dims x/y)."""
    path = tmp_path / "sim.nc"
    x, y = swarm(5, n=20)
    with netCDF4.Dataset(path, "w") as ds:
        ds.config = json.dumps({"tank": {"size": SIZE, "cells": CELLS}})
        ds.seed = 11
        ds.code_version = "0.1.0"
        for dim, n in (("time", None), ("agent", 20), ("y", CELLS), ("x", CELLS)):
            ds.createDimension(dim, n)
        ds.createVariable("time", "f8", ("time",))[:] = TIMES
        centres = (np.arange(CELLS) + 0.5) * SIZE / CELLS
        ds.createVariable("x_centre", "f8", ("x",))[:] = centres
        ds.createVariable("y_centre", "f8", ("y",))[:] = centres
        solid = np.zeros((CELLS, CELLS), np.int8)
        solid[0], solid[-1], solid[:, 0], solid[:, -1] = 1, 1, 1, 1
        ds.createVariable("solid", "i1", ("y", "x"))[:] = solid
        ds.createVariable("x", "f8", ("time", "agent"))[:] = x
        ds.createVariable("y", "f8", ("time", "agent"))[:] = y
        ds.createVariable("tracer", "f4", ("time", "y", "x"))[:] = np.full(
            (TIMES.size, CELLS, CELLS), 0.1)
    m = analyze_runs([path], cluster_radius=0.5)
    assert int(m["seed"].values[0]) == 11
    assert np.allclose(m["tracer_ratio"].values, 1.0, atol=1e-6)


def test_register_cli_plugs_into_another_parser_and_plot_draws_pngs(tmp_path):
    parser = argparse.ArgumentParser(prog="jelly-sim")
    register_cli(parser.add_subparsers(dest="command", required=True))
    run = write_run(tmp_path / "r.nc", *swarm(6, contract=0.5))
    out = tmp_path / "metrics.nc"
    args = parser.parse_args(["analyze", str(run), "--out", str(out), "--window", "5", "30",
                              "--quiet"])
    assert args.func(args) == 0
    args = parser.parse_args(["plot", str(out), "--out-dir", str(tmp_path / "png")])
    assert args.func(args) == 0
    for panel in ("timeseries", "csd", "density"):
        png = tmp_path / "png" / f"metrics_{panel}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", panel
    assert main(["plot", str(run)]) == 2  # a run file is not a metrics file


def test_plot_replaces_pictures_only_when_asked(tmp_path, capsys):
    run = write_run(tmp_path / "r.nc", *swarm(6, contract=0.5))
    metrics = tmp_path / "metrics.nc"
    assert main(["analyze", str(run), "--out", str(metrics), "--window", "5", "30",
                 "--quiet"]) == 0
    out = tmp_path / "png"
    assert main(["plot", str(metrics), "--out", str(out)]) == 0
    first = {p.name: p.read_bytes() for p in out.glob("*.png")}
    assert set(first) == {f"metrics_{p}.png" for p in ("timeseries", "csd", "density")}
    (out / "metrics_csd.png").write_bytes(b"mine")  # a picture the user changed
    capsys.readouterr()
    assert main(["plot", str(metrics), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exist: pass --overwrite" in err and err.count("\n") == 1
    assert (out / "metrics_csd.png").read_bytes() == b"mine"  # nothing replaced
    kept = out / ".partial-plot"
    assert {p.name for p in kept.glob("*.png")} == set(first)  # nothing drawn is lost
    assert main(["plot", str(metrics), "--out", str(out), "--overwrite"]) == 0
    assert (out / "metrics_csd.png").read_bytes()[:4] == b"\x89PNG"
    assert not kept.exists()
