"""Fit quality on tracks simulated from a known config (1 cm position noise, 5 % of the
frames missing): twin runs of the true config come closer to them than a config with a
clearly wrong V0 and lambda_theta on the statistics those parameters set; the report's
dataset and its figure hold every statistic; bad input is named."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from jelly_analysis_node.figures.fit_quality import fit_quality_figure
from jelly_analysis_node.observables import NAMES, Observables
from jelly_analysis_node.statistics import TankGeometry
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.quality import distance_table, fit_quality
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

FPS = 10.0
NOISE = 0.01  # m, per axis
TANK_SIZE = 10.0
TANK = TankGeometry.walled(TANK_SIZE, 41)
# what V0 and lambda_theta set
SWIMMING = ("speed", "heading_autocorrelation", "msd")


@pytest.fixture(scope="module")
def configs():
    true = load_config(overrides={
        "agents.n": 64, "agents.init_box": 8.0, "tank.size": TANK_SIZE, "tank.cells": 41,
        "signaling.eps_phi0": 0.0, "noise.lambda_theta": 2.0, "noise.d_theta": 0.2,
        "flow.kind": "none"})  # tau_p = 20 s
    wrong = true.updated({"swimming.v0": 0.4, "noise.lambda_theta": 0.5})  # tau_p = 1.25 s
    return true, wrong


@pytest.fixture(scope="module")
def observed(configs):
    true, _ = configs
    tracks = simulate_tracks(true.updated({"run.dt": frame_step(FPS)}), FPS, 60.0, seed=11)
    rng = np.random.default_rng(0)
    tracks.positions += rng.normal(0.0, NOISE, tracks.positions.shape)
    tracks.positions[rng.random(tracks.positions.shape[:2]) < 0.05] = np.nan
    return tracks


@pytest.fixture(scope="module")
def quality(observed, configs):
    true, wrong = configs
    return fit_quality(observed, TANK, true, wrong, runs=2, seed=3, targeted=SWIMMING)


def test_the_true_config_is_closer_on_what_it_targets(quality):
    assert quality.targeted == SWIMMING
    assert all(quality.improved.values()), distance_table(quality)
    d = quality.distances
    for name in SWIMMING:
        assert d["fitted"][name] < 0.05 and d["base"][name] > 0.3, distance_table(quality)
    assert set(d["fitted"]) == set(NAMES)
    # the twin runs carry the observed tracks' noise, estimated from them
    assert quality.tracker_noise == pytest.approx(NOISE, rel=0.1)


def test_the_report_dataset_holds_curves_and_distances(quality, tmp_path):
    ds = quality.to_dataset()
    assert list(ds["config"].values) == ["fitted", "base"]
    assert ds["distance"].shape == (2, 2, len(NAMES))
    for name in NAMES:
        assert ds[f"{name}_twin"].dims[:2] == ("config", "run")
        assert ds[f"{name}_observed"].attrs["units"]
        assert ds[f"{name}_observed"].attrs["distance"]
    for config, by_name in quality.distances.items():
        np.testing.assert_allclose(ds["distance_mean"].sel(config=config).values,
                                   [by_name[n] for n in NAMES])
    assert [str(s) for s in ds["statistic"].values[ds["targeted"].values == 1]] == list(SWIMMING)
    path = tmp_path / "report.nc"
    ds.to_netcdf(path)
    with xr.open_dataset(path) as back:
        np.testing.assert_allclose(back["speed_twin"].values, ds["speed_twin"].values)
        assert back["rule"].sel(statistic="msd").item() == ds["rule"].sel(statistic="msd").item()


def test_the_figure_has_a_panel_per_statistic(quality, tmp_path):
    from matplotlib.image import imread

    path = tmp_path / "report.nc"
    quality.to_dataset().to_netcdf(path)
    with xr.open_dataset(path) as ds:  # redrawn from the report's file
        fig = fit_quality_figure(ds, tmp_path / "sub" / "fit_quality.png", dpi=50)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == len(NAMES)
    d = quality.distances
    speed = next(ax for ax in panels if ax.get_title().startswith("chord speed"))
    assert f"fitted {d['fitted']['speed']:.3g}" in speed.get_title()
    assert f"base {d['base']['speed']:.3g}" in speed.get_title()
    assert speed.get_title().splitlines()[0].endswith("*")  # targeted
    image = imread(tmp_path / "sub" / "fit_quality.png")
    assert image.shape[0] > 100 and image.shape[1] > 200
    assert image[..., :3].std() > 0.05


def test_bad_input_is_named(observed, configs):
    true, wrong = configs
    with pytest.raises(ValueError, match="runs"):
        fit_quality(observed, TANK, true, wrong, runs=0)
    with pytest.raises(ValueError, match="not computed"):
        fit_quality(observed, TANK, true, wrong,
                    observables=Observables(TANK, names=["speed"]), targeted=["msd"])
    without_rate = type(observed)(**{**observed.__dict__, "fps": None})
    with pytest.raises(ValueError, match="frame rate"):
        fit_quality(without_rate, TANK, true, wrong)

