"""`jelly-sim figures`: every paper sweep's --quick variant runs on a loopback LocalCluster and
its figure panels are drawn, non-empty; the numbers the panels show give known answers, and the
figures colour clusters as the dashboard does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from matplotlib.image import imread
from paths import REPO

from jelly_analysis_node import inflow
from jelly_analysis_node.figures import analysis, canvas, panels, results
from jelly_analysis_node.figures.maps import fig_clusters
from jelly_analysis_node.statistics import cluster_labels
from jelly_analysis_node.viz import palette
from jelly_sim_node.apps import cli
from jelly_sim_node.apps import sweep as sw

ROOT = REPO
SWEEPS = sorted((ROOT / "sweeps").glob("*.yaml"))
EXPECTED = {  # panels each quick variant must yield (the sweep file's figures.panels)
    "exp1_eps_phi0": {"summary", "snapshots", "timeseries", "csd_time", "csd"},
    "exp1_sphi2_dphi": {"summary", "times", "transients", "clusters", "csd_time", "csd",
                        "snapshots", "timeseries"},
    "exp2_gamma": {"summary", "snapshots", "timeseries", "csd_time", "csd"},
    "exp3_behaviours": {"snapshots", "flow", "density", "timeseries"},
    "exp3_eps_phi0": {"snapshots", "density", "timeseries"},
    "exp3_causes": {"snapshots", "flow", "density"},
}


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    """Every --quick sweep, one LocalCluster: {sweep name: (results.nc, report)}."""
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
    for name, (results_nc, report) in quick_results.items():
        assert report.ok, (name, report.failed)
        with xr.open_dataset(results_nc) as ds:
            assert ds["done"].values.all(), name
            assert ds.attrs["quick"] == 1
            assert np.isfinite(ds["R_min"].values).all(), name


def test_figures_are_written_and_not_blank(quick_results, tmp_path):
    for name, (results_nc, _) in quick_results.items():
        notes: list[str] = []
        written = panels.make_figures(results_nc, tmp_path, log=notes.append, dpi=50)
        drawn = {p.stem.removeprefix(f"{name}_quick_") for p in written}
        assert drawn == EXPECTED[name], (name, drawn, notes)
        table = (tmp_path / f"{name}_quick_table.md").read_text()
        points = len(xr.open_dataset(results_nc)["point_label"].values.flat)
        assert table.count("\n| ") == points + 1
        for png in written:
            assert png.stat().st_size > 5_000, png
            image = imread(png)
            assert image.shape[0] > 150 and image.shape[1] > 250
            assert image[..., :3].std() > 0.05, f"{png} looks blank"


def test_figures_cli_and_its_errors(quick_results, tmp_path, capsys):
    results_nc, _ = quick_results["exp1_eps_phi0"]
    folder = Path(results_nc).parent
    assert cli.main(["figures", str(folder), "--out", str(tmp_path), "--panels", "summary",
                     "csd", "--dpi", "50"]) == 0
    assert capsys.readouterr().out.count("wrote") == 2
    assert cli.main(["figures", str(tmp_path / "nothing"), "--out", str(tmp_path)]) == 2
    assert "no such results file" in capsys.readouterr().err
    flowless, _ = quick_results["exp1_sphi2_dphi"]
    assert cli.main(["figures", str(flowless), "--out", str(tmp_path), "--panels",
                     "flow"]) == 2
    assert "no flow" in capsys.readouterr().err


def test_summary_marks_gamma_crit_and_selection_falls_back_to_the_nearest(quick_results):
    results_nc, _ = quick_results["exp2_gamma"]
    ds = results.open_results(results_nc)
    assert results.hints(ds)["gamma_crit"] is True
    notes: list[str] = []
    sub = results.select(ds, {"gamma": 0.0019}, notes=notes)
    assert float(sub["gamma"]) == 0.0016 and "nearest 0.0016" in notes[0]
    with pytest.raises(results.FigureError, match="not in the sweep"):
        results.select(ds, {"gamma": 0.0019}, strict=True)
    with pytest.raises(results.FigureError, match="not an axis"):
        results.select(ds, {"eps": 1})
    cfg = results.point_config(ds.isel(gamma=0))
    j = analysis.tracer_rate(cfg, analysis.fluid_area(ds))
    # J = C_phi N Omega / (2 pi A) on grid 2's fluid area (39 x 39 cells of 90/41 m)
    assert j == pytest.approx(0.00031 * 1024 * 7.54 / (2 * np.pi * (39 * 90 / 41) ** 2))
    assert analysis.critical_gamma(cfg, analysis.fluid_area(ds)) == pytest.approx(
        j / cfg["signaling"]["s_phi2"])


def test_abs_vorticity_of_solid_body_rotation_is_twice_the_rate():
    n, dx, omega = 21, 0.5, 0.01
    centre = (np.arange(n) + 0.5) * dx
    x, y = np.meshgrid(centre, centre)
    c = 10.5 * dx / 2 + 0.0
    u, v = -omega * (y - c), omega * (x - c)
    solid = np.zeros((n, n), dtype=bool)
    solid[0], solid[-1], solid[:, 0], solid[:, -1] = True, True, True, True
    vort = analysis.abs_vorticity(u, v, solid, dx)
    assert np.isnan(vort[solid]).all()
    np.testing.assert_allclose(vort[3:-3, 3:-3], 2 * omega)


def test_quick_time_resolved_csd_averages_to_every_windowed_csd(quick_results):
    """Fig. 4b against Fig. 4c: over the bins that tile a window (the quick runs' bins are
    single 0.5 s frames) the sample-weighted mean of csd_over_time is that window's csd."""
    results_nc, _ = quick_results["exp1_sphi2_dphi"]
    ds = results.open_results(results_nc)
    assert ds["csd_over_time"].dims == ("d_phi", "s_phi2", "csd_time", "cluster_size")
    assert ds["csd_time"].attrs["bin_width"] == pytest.approx(0.5)
    rho, samples = ds["csd_over_time"], ds["csd_time_samples"]
    for name, (t0, t1) in results.windows(ds).items():
        var = "csd" if name == "clustering" else f"csd_{name}"
        inside = (ds["csd_time"] >= t0) & (ds["csd_time"] <= t1)
        mean = (rho * samples).where(inside).sum("csd_time") / samples.where(inside).sum(
            "csd_time")
        np.testing.assert_allclose(mean.values, ds[var].values, rtol=1e-12, atol=1e-15,
                                   err_msg=var)


def test_cluster_colours_follow_the_cluster_labels():
    frame = np.array([[10.0, 10.0], [10.3, 10.0], [10.6, 10.0],  # a cluster of 3
                      [20.0, 20.0], [20.3, 20.0],  # a pair
                      [5.0, 25.0], [np.nan, np.nan], [15.0, 15.0]])  # alone, lost, alone
    labels, _ = cluster_labels(frame, 0.5)
    colours = palette.cluster_colours(labels)
    assert colours.dtype == np.uint8 and colours.shape == (8, 3)
    assert (colours[:3] == palette.CLUSTER_COLOURS[0]).all()
    assert (colours[3:5] == palette.CLUSTER_COLOURS[1]).all()
    for k in (5, 6, 7):  # solitary agents and the lost track: grey
        assert tuple(colours[k]) == palette.SOLITARY_GREY
    assert palette.in_clusters(labels).tolist() == [True] * 5 + [False] * 3
    streams = {tuple(c) for c in palette.STREAM_COLOURS.values()}
    assert not streams & {tuple(c) for c in palette.CLUSTER_COLOURS}  # streams stay apart
    np.testing.assert_allclose(palette.as_floats(colours) * 255, colours)


def test_figures_and_dashboard_give_a_cluster_the_same_colour(quick_results, tmp_path,
                                                               monkeypatch):
    """Fig. 4a of a quick sweep and the rerun recording of the same snapshot: every agent
    gets the same colour from the one palette and the one labelling rule."""
    from jelly_analysis_node.viz.rerun_log import TwinLogger, read_recording

    results_nc, _ = quick_results["exp1_sphi2_dphi"]
    ds = results.open_results(results_nc)
    h = results.hints(ds)
    drawn = []
    monkeypatch.setattr(results.Drawing, "save", lambda self, fig, panel: drawn.append(fig))
    fig_clusters(results.Drawing(ds, h, tmp_path, "t", 50))
    _, sub, run, k = results.snapshot_of(ds, results.figure3_selection(h, "clusters"),
                                         (h.get("clusters") or {}).get("time"), "clusters")
    positions = np.column_stack([sub["snap_x"].values[run, k], sub["snap_y"].values[run, k]])
    labels, sizes = cluster_labels(positions, float(ds.attrs["cluster_radius"]))
    assert (sizes >= 2).sum() >= 2  # a frame with clusters to tell apart
    member = palette.in_clusters(labels)
    solitary, clustered = drawn[0].axes[0].collections[-2:]
    figure_colours = np.concatenate([solitary.get_facecolors(), clustered.get_facecolors()])
    figure_rgb = np.rint(figure_colours[:, :3] * 255).astype(np.uint8)
    logger = TwinLogger.open(save=tmp_path / "clusters.rrd",
                             cluster_radius=float(ds.attrs["cluster_radius"]))
    logger.log_agents("sim", 0.0, positions)
    logger.close()
    (_, row), = [r for r in read_recording(tmp_path / "clusters.rrd")["/tank/sim/agents"]
                 if r[0] is not None]
    rgba = np.array(row["Points3D:colors"], dtype=np.uint32)
    dashboard_rgb = np.stack([(rgba >> s) & 0xFF for s in (24, 16, 8)], axis=1)
    order = np.concatenate([np.flatnonzero(~member), np.flatnonzero(member)])
    np.testing.assert_array_equal(figure_rgb, dashboard_rgb[order])
    np.testing.assert_array_equal(dashboard_rgb, palette.cluster_colours(labels))


def test_a_saved_figure_has_the_resolution_it_was_given(tmp_path):
    fig = canvas.new_figure(2.0, 1.5)
    fig.subplots().plot([0, 1], [0, 1])
    path = canvas.save_figure(fig, tmp_path / "sub" / "line.png", dpi=40)
    assert imread(path).shape[:2] == (60, 80)


def jet_fed_from_one_side(direction: float = 1.0):
    """A uniform jet of 0.1 m/s for 3 < x < 7 m in a walled 10 m tank, along x, fed by a
    0.01 m/s stream: with the flow along +x it enters the jet (|U| rising downstream) at the
    left edge |U| = 0.03 m/s and leaves it at the right edge."""
    n, dx = 40, 0.25
    centres = (np.arange(n) + 0.5) * dx
    x, _ = np.meshgrid(centres, centres)
    speed = 0.01 + 0.09 * 0.5 * (np.tanh(2 * (x - 3)) - np.tanh(2 * (x - 7)))
    solid = np.zeros((n, n), dtype=bool)
    solid[0], solid[-1], solid[:, 0], solid[:, -1] = True, True, True, True
    # where 0.01 + 0.045 (tanh(2 (x - 3)) + 1) = 0.03 (the far tanh is 1 to 1e-6)
    edge = 3 + np.arctanh(0.02 / 0.045 - 1) / 2
    return centres, direction * speed, np.zeros_like(speed), solid, edge


def test_turning_shock_is_the_inflow_edge_of_the_counter_current_region():
    centres, u, v, solid, edge = jet_fed_from_one_side()
    shock = inflow.turning_shock(centres, centres, u, v, solid, 0.03)
    assert len(shock) == 1
    line = shock[0]
    np.testing.assert_allclose(line[:, 0], edge, atol=0.02)  # on |U| = S_U2, inflow side
    assert line[:, 1].min() < 1.0 and line[:, 1].max() > 9.0  # across the tank to the walls
    # the same contour on the outflow side (x = 10 - edge) carries no shock
    assert not any((abs(part[:, 0] - (10 - edge)) < 0.5).any() for part in shock)
    # reversed flow: the jet is entered from the right, the shock moves there
    reversed_shock = inflow.turning_shock(centres, centres, -u, v, solid, 0.03)
    assert len(reversed_shock) == 1
    np.testing.assert_allclose(reversed_shock[0][:, 0], 10 - edge, atol=0.02)
    # no counter-current region (or no flow): no contour, no shock
    assert inflow.turning_shock(centres, centres, u, v, solid, 0.5) == []
    assert inflow.turning_shock(centres, centres, 0 * u, v, solid, 0.03) == []


def test_turning_shock_on_a_closed_contour_keeps_only_the_upstream_arc():
    """A round jet patch in a uniform 0.01 m/s stream along +x: the flow enters the closed
    contour |U| = S_U2 on its upstream (left) half only; that half is one unbroken arc."""
    n, dx = 60, 0.25
    centres = (np.arange(n) + 0.5) * dx
    x, y = np.meshgrid(centres, centres)
    r = np.hypot(x - 7.5, y - 7.5)
    u = 0.01 + 0.09 * np.exp(-(r / 2.0) ** 2)
    solid = np.zeros((n, n), dtype=bool)
    shock = inflow.turning_shock(centres, centres, u, 0 * u, solid, 0.03)
    assert len(shock) == 1
    arc = shock[0]
    radius = 2.0 * np.sqrt(np.log(0.09 / 0.02))
    np.testing.assert_allclose(np.hypot(arc[:, 0] - 7.5, arc[:, 1] - 7.5), radius, atol=0.03)
    assert (arc[:, 0] < 7.5 + 0.2).all()  # upstream half only
    assert arc[:, 1].min() < 7.5 - 0.9 * radius and arc[:, 1].max() > 7.5 + 0.9 * radius


def test_the_twin_figure_draws_both_tanks_at_one_scale_and_the_forecasts(tmp_path):
    from matplotlib.image import imread

    from jelly_analysis_node.figures.twin import ForecastPoint, TankView, twin_figure

    rng = np.random.default_rng(0)
    solid = np.zeros((6, 6), bool)
    solid[[0, -1]] = solid[:, [0, -1]] = True
    sim = TankView(rng.uniform(1, 3.5, (50, 2)), rng.uniform(-3, 3, 50), 12.0)
    observed = TankView(np.vstack([rng.uniform(1, 3.5, (40, 2)), np.full((5, 2), np.nan)]),
                        None, 12.0)
    series = {"sim": [(0.0, 0.3), (12.0, 0.35)], "observed": [(0.0, 0.3), (12.0, 0.25)]}
    forecasts = [ForecastPoint(10.0, 0.32, 0.3, 0.36)]
    fig = twin_figure(tmp_path / "twin.png", solid, 4.5, 0.1,
                      {"sim": sim, "observed": observed}, series, forecasts, dpi=50)
    tanks, curve = fig.axes[:2], fig.axes[2]
    assert [ax.get_xlim() for ax in tanks] == [(0.0, 4.5)] * 2
    assert [ax.get_ylim() for ax in tanks] == [(0.0, 4.5)] * 2
    assert tanks[1].get_title() == "observed: 40 animals at t = 12.0 s"  # the lost are not drawn
    assert [t.get_text() for t in curve.get_legend().get_texts()] == [
        "sim", "observed", "forecast (ensemble mean, range)"]
    image = imread(tmp_path / "twin.png")
    assert image.shape[1] > 2 * image.shape[0] and image[..., :3].std() > 0.05
