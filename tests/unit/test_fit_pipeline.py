"""`jelly-sim fit` from a tracking file to a running twin: tracks simulated with known
parameters (20 agents in a 10 m tank, wall turning at 2 rad/s, 10 fps, 1 cm noise, 5 % of
frames missing), written as CSV, fitted on the command line; FIT.yaml is a complete config
whose fitted values recover the truth, REPORT.nc holds every estimate with its interval
and the fit quality, and the fitted twin is closer to the tracks than the base config on
every statistic the fit targets.

The base config differs from the truth in the kinematics only (the paper's V0,
lambda_theta, D_theta, wall turning; no tracer coupling on either side), so the quality
comparison isolates what the kinematic fit buys.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
import yaml

from jelly_sim_node import Simulation, load_config
from jelly_sim_node.apps.cli import main
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

FPS = 10.0
TANK, CELLS = 10.0, 14
DX = TANK / CELLS
QUALITY_RUNS = 4
TRUTH = {"agents.n": 20, "agents.init_box": 8.0, "tank.size": TANK, "tank.cells": CELLS,
         "swimming.v0": 0.2, "noise.lambda_theta": 1.0, "noise.d_theta": 0.02,
         "walls.turning_rate": 2.0, "signaling.eps_phi0": 0.0}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """The simulated recording as the files a user has: tracks.csv, cal.yaml, base.yaml."""
    tmp = tmp_path_factory.mktemp("fit")
    cfg = load_config(overrides={**TRUTH, "run.dt": frame_step(FPS)})
    tracks = simulate_tracks(cfg, FPS, 300.0, seed=3)
    rng = np.random.default_rng(0)
    pos = tracks.positions - DX + rng.normal(0.0, 0.01, tracks.positions.shape)  # tank metres
    pos[rng.random(pos.shape[:2]) < 0.05] = np.nan
    rows = ["frame,id,x,y"] + [f"{k},{i},{x:.5f},{y:.5f}" for k, frame in enumerate(pos)
                               for i, (x, y) in enumerate(frame) if np.isfinite(x)]
    (tmp / "tracks.csv").write_text("\n".join(rows) + "\n")
    (tmp / "cal.yaml").write_text(f"type: scale_offset\nscale: 1.0\noffset: [0.0, 0.0]\n"
                                  f"flip_y: false\ntank_size: {TANK - 2 * DX}\n")
    (tmp / "base.yaml").write_text("signaling:\n  eps_phi0: 0.0\n")
    return tmp


def fit_arguments(tmp) -> list[str]:
    return ["fit", str(tmp / "tracks.csv"), "--calibration", str(tmp / "cal.yaml"),
            "--fps", str(FPS), "--base", str(tmp / "base.yaml"), "--bootstrap", "8",
            "--quiet"]


@pytest.fixture(scope="module")
def fitted(recording):
    """Runs the fit once: (exit code, FIT.yaml, REPORT.nc, REPORT.png). Four quality runs:
    with two, the wall-distance statistic of 20 agents varies from run to run by about its
    difference between the fitted and the base config."""
    out, report, png = (recording / name for name in ("FIT.yaml", "REPORT.nc", "REPORT.png"))
    code = main([*fit_arguments(recording), "--quality-runs", str(QUALITY_RUNS), "--out", str(out),
                 "--report", str(report), "--png", str(png)])
    return code, out, report, png


def test_fit_yaml_is_a_complete_config_with_a_header(fitted):
    code, out, _, _ = fitted
    assert code == 0
    text = out.read_text()
    header = [line for line in text.splitlines() if line.startswith("#")]
    assert "tracks.csv" in header[0]
    assert any(line.startswith("# data: csv tracks, 3001 frames at 10 fps") for line in header)
    assert any(line.startswith("# method:") for line in header)
    assert any(line.startswith("# date: ") for line in header)
    cfg = load_config(out)
    assert set(cfg.flat()) == set(load_config().flat())  # every key written
    sim = Simulation(cfg)
    sim.run_until(2.0)  # it runs
    assert sim.n_agents == cfg.agents.n


def test_the_fitted_twin_recovers_the_tank_and_the_animals(fitted):
    cfg = load_config(fitted[1])
    assert cfg.agents.n in (19, 20)  # the median per frame of animals seen, 5 % missing
    assert cfg.tank.size == pytest.approx(TANK, rel=0.08)
    assert abs(cfg.tank.cells - CELLS) <= 1
    assert cfg.swimming.v0 == pytest.approx(0.2, rel=0.1)
    tau = cfg.noise.lambda_theta ** 2 / cfg.noise.d_theta
    assert tau == pytest.approx(50.0, rel=0.25)
    assert cfg.walls.turning_rate == pytest.approx(2.0, rel=0.3)
    assert cfg.signaling.eps_phi0 == 0.0  # not inferred: kept from --base


def test_fitted_keys_carry_their_interval_in_comments(fitted):
    lines = fitted[1].read_text().splitlines()
    v0 = next(line for line in lines if line.strip().startswith("v0:"))
    assert "# fitted" in v0 and "(95%)" in v0
    eps = next(line for line in lines if line.strip().startswith("eps_phi0:"))
    assert "#" not in eps
    data = yaml.safe_load(fitted[1].read_text())
    assert data["swimming"]["v0"] == load_config(fitted[1]).swimming.v0


def test_the_report_holds_every_estimate_and_the_quality(fitted):
    with xr.open_dataset(fitted[2]) as ds:
        identified = ds["identified"].values.astype(bool)
        has_interval = np.isfinite(ds["low"].values)
        assert identified[has_interval].all()
        lo, value, hi = (ds[k].values[has_interval] for k in ("low", "value", "high"))
        assert (lo <= value).all() and (value <= hi).all()
        names = [str(n) for n in ds["estimate"].values]
        for symbol in ("V0", "lambda_theta", "D_theta", "tau_p", "R_i", "d*", "kappa", "N"):
            assert symbol in names
        assert ds.attrs["heading_data_animals"] == 20
        assert "fitted_config" in ds.attrs
    with xr.open_dataset(fitted[2], group="quality") as q:
        assert "distance_mean" in q and q["distance"].sizes["run"] == QUALITY_RUNS
    assert fitted[3].stat().st_size > 10_000


def test_the_fit_reduces_every_distance_it_targets(fitted):
    with xr.open_dataset(fitted[2], group="quality") as q:
        d = q["distance_mean"]
        targeted = [str(n) for n in q["statistic"].values if bool(q["targeted"].sel(
            statistic=n))]
        assert {"speed", "heading_autocorrelation", "msd", "wall_distance"} <= set(targeted)
        assert "nearest_neighbour_distance" not in targeted  # R_i: the base value is within
        for name in targeted:
            assert float(d.sel(config="fitted", statistic=name)) < float(
                d.sel(config="base", statistic=name)), name


def test_the_collective_fit_runs_from_the_command_line(recording):
    """--collective with --infer: the posterior goes into FIT.yaml's values and comments and
    into the report (a tiny population: the recovery itself is test_collective_fit's)."""
    out, report = recording / "collective.yaml", recording / "collective.nc"
    code = main([*fit_arguments(recording), "--collective", "--infer", "s_phi1=100:800",
                 "--population", "12", "--generations", "1", "--quality-runs", "0",
                 "--out", str(out), "--report", str(report)])
    assert code == 0
    text = out.read_text()
    assert ("collective: ABC-SMC (pyabc) of signaling.eps_phi0, signaling.s_phi2, "
            "signaling.s_phi1: ") in text
    with xr.open_dataset(report, group="collective") as c:
        assert list(c["parameter"].values) == ["signaling.eps_phi0", "signaling.s_phi2",
                                               "signaling.s_phi1"]
        assert c.attrs["total_simulations"] >= 12
        median = float(c["posterior_median"].sel(parameter="signaling.s_phi1"))
    with xr.open_dataset(report) as ds:
        row = ds.sel(estimate="s_phi1")
        assert float(row["confidence"]) == 0.9
        lines = text.splitlines()
        s_phi1 = next(line for line in lines if line.strip().startswith("s_phi1:"))
        if int(row["identified"]):
            assert load_config(out).signaling.s_phi1 == pytest.approx(median)
        else:
            assert "not identified" in s_phi1 and load_config(out).signaling.s_phi1 == 400.0
