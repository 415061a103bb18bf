"""`jelly-sim fit` on real recordings: the whole TRex swarm (~900 sunbleak in a 3 m tank,
40 fps, calibrated) and idtracker.ai's 100-fish array (pixels, no frame rate: --fps and
--tank-size). Both write a complete FIT.yaml; a fish's bell pulse is reported as not
identified, never invented; N is the median number of fish seen per frame."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from paths import REPO, SHARED_TRACKING

from jelly_analysis_node import load_tracks
from jelly_sim_node import Simulation, load_config
from jelly_sim_node.apps.cli import main

TREX_SWARM = SHARED_TRACKING / "trex_sunbleak1024" / "swarm_all_frames0-1999"
IDTRACKER_100 = SHARED_TRACKING / "idtrackerai_trajectorytools" / "test_trajectories.npy"

pytestmark = pytest.mark.skipif(not SHARED_TRACKING.is_dir(),
                                reason="the shared tracking data are not beside the checkout")


def fit(tmp_path, source, *options) -> tuple[int, xr.Dataset]:
    out, report = tmp_path / "fit.yaml", tmp_path / "fit.nc"
    code = main(["fit", str(source), *map(str, options), "--bootstrap", "4", "--quality-runs", "0",
                 "--out", str(out), "--report", str(report), "--quiet"])
    return code, xr.load_dataset(report) if report.exists() else None


def check_fit(tmp_path, report: xr.Dataset, seen_per_frame: np.ndarray) -> None:
    cfg = load_config(tmp_path / "fit.yaml")
    assert cfg.agents.n == round(float(np.median(seen_per_frame)))
    rows = report.sel(estimate=["Omega", "J_v"])
    assert not rows["identified"].values.any()  # fish do not pulse
    assert (rows["value"].values == [cfg.bell.omega, cfg.swimming.jv]).all()  # the base's
    assert cfg.swimming.v0 > 0 and cfg.noise.d_theta > 0
    v0 = report.sel(estimate="V0")
    assert v0["low"] <= v0["value"] <= v0["high"]
    Simulation(cfg).run_until(1.0)  # the twin runs


def test_the_whole_trex_swarm_is_fitted(tmp_path):
    code, report = fit(tmp_path, TREX_SWARM, "--calibration",
                       REPO / "config" / "calibration_trex_demo.yaml")
    assert code == 0
    tracks = load_tracks(TREX_SWARM, calibration=REPO / "config" / "calibration_trex_demo.yaml")
    check_fit(tmp_path, report, np.isfinite(tracks.positions[..., 0]).sum(axis=1))
    cfg = load_config(tmp_path / "fit.yaml")
    assert cfg.agents.n > 800 and cfg.run.duration == pytest.approx(50.0, rel=0.01)


def test_the_idtracker_100_fish_are_fitted_with_a_given_frame_rate_and_tank(tmp_path):
    code, report = fit(tmp_path, IDTRACKER_100, "--fps", "32", "--tank-size", "1.5")
    assert code == 0
    tracks = load_tracks(IDTRACKER_100, fps=32.0)
    check_fit(tmp_path, report, np.isfinite(tracks.positions[..., 0]).sum(axis=1))
    assert "extent is scaled to the 1.5 m tank" in report.attrs["notes"]


def test_the_idtracker_array_without_a_frame_rate_asks_for_one(tmp_path, capsys):
    code, report = fit(tmp_path, IDTRACKER_100, "--tank-size", "1.5")
    assert code == 2 and report is None
    assert "no frame rate; give it with --fps" in capsys.readouterr().err
