"""`jelly_analysis_node.inflow` and `jelly-sim inflow`: agents placed by hand give the exact
fractions near the openings and in the upper-right quarter, density peaks at known places
give the persistent clusters at known distances from a turning shock whose line is known;
the window is honoured; bad input is one line; a real grid-2 run goes through the command."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from jelly_analysis_node import inflow
from jelly_analysis_node.run_files import FIELD_DIMS, RunFileError, run_dataset
from jelly_analysis_node.statistics.tank import TankGeometry
from jelly_sim_node import params
from jelly_sim_node.apps import cli
from jelly_sim_node.physics.grid import Grid

SIZE, CELLS = 20.0, 20  # dx = 1 m: fluid from 1 to 19 m
S_U2 = 0.03
CONFIG = {"tank": {"size": SIZE, "cells": CELLS}, "counter_current": {"s_u2": S_U2},
          "flow": {"inlets": [{"wall": "north", "start": 9.5, "end": 11.5}],
                   "outlets": [{"wall": "east", "start": 2.0, "end": 3.0}]}}
# Inlet: cells 9-11 of the north wall, face y = 19 m, 9 <= x <= 12; outlet: cell 2 of the
# east wall, face x = 19 m, 2 <= y <= 3.
BLOBS = {(8, 8): 390, (14, 4): 100, (10, 11): 100}  # cell (i, j) -> agents in it
SINGLES = {  # frame -> (positions, near the outlet within 3 m, near the inlet, upper right)
    "A": ([(17, 2.5), (18.5, 5.5), (16.5, 5.0), (10.5, 17), (13, 16.5), (13, 15.5), (5, 5),
           (3, 15), (15, 12), (12, 3)], 2, 2, 4),
    "B": ([(18.5, 2.2), (18.5, 2.8), (17.5, 3.0), (5, 5), (5, 6), (5, 7), (3, 15), (4, 15),
           (12, 3), (15, 12)], 3, 0, 1),
}
N = sum(BLOBS.values()) + 10


def frame(name: str, rng) -> tuple[np.ndarray, np.ndarray]:
    x, y = [], []
    for (i, j), n in BLOBS.items():
        x += list(i + rng.uniform(0.1, 0.9, n))
        y += list(j + rng.uniform(0.1, 0.9, n))
    x += [p[0] for p in SINGLES[name][0]]
    y += [p[1] for p in SINGLES[name][0]]
    return np.array(x), np.array(y)


def tank_run() -> xr.Dataset:
    """Frames at 0 s (everyone at the outlet, a flow of 0.01 x m/s), 10 s (A) and 20 s (B,
    one agent lost), both in the flow u = 0.005 x m/s, v = 0: |U| = S_U2 on x = 6 m, and the
    flow runs into the faster water there, so that line is the turning shock."""
    rng = np.random.default_rng(0)
    xa, ya = frame("A", rng)
    xb, yb = frame("B", rng)
    xb[0] = yb[0] = np.nan  # a lost track in B (of the blob at (8, 8))
    x0, y0 = np.full(N, 18.5), np.linspace(2.1, 2.9, N)
    ds = run_dataset(np.stack([x0, xa, xb]), np.stack([y0, ya, yb]), [0.0, 10.0, 20.0],
                     size=SIZE, cells=CELLS, config=CONFIG)
    centres = ds["x_centre"].values
    solid = ds["solid"].values.astype(bool)
    u = np.stack([np.where(solid, 0.0, c * np.broadcast_to(centres, solid.shape))
                  for c in (0.01, 0.005, 0.005)])
    ds["u"] = (FIELD_DIMS, u.astype(np.float32))
    ds["v"] = (FIELD_DIMS, np.zeros_like(u, dtype=np.float32))
    return ds


def test_fractions_near_the_openings_and_in_the_quarters_are_exact():
    places = inflow.measure_run(tank_run(), window=(5.0, 20.0), near=3.0)
    assert places.frames == 2 and (places.first_time, places.last_time) == (10.0, 20.0)
    (_, out_a, in_a, quarter_a), (_, out_b, in_b, quarter_b) = SINGLES["A"], SINGLES["B"]
    quarter_a, quarter_b = quarter_a + BLOBS[(10, 11)], quarter_b + BLOBS[(10, 11)]
    assert places.near_outlet == pytest.approx((out_a / N + out_b / (N - 1)) / 2, abs=1e-15)
    assert places.near_inlet == pytest.approx((in_a / N + in_b / (N - 1)) / 2, abs=1e-15)
    assert places.quiet_quarter == pytest.approx((quarter_a / N + quarter_b / (N - 1)) / 2,
                                                 abs=1e-15)
    lower_right = [BLOBS[(14, 4)] + sum(x > SIZE / 2 and y < SIZE / 2
                                        for x, y in SINGLES[f][0]) for f in "AB"]
    assert places.lower_right_quarter == pytest.approx(
        (lower_right[0] / N + lower_right[1] / (N - 1)) / 2, abs=1e-15)
    assert places.n_agents == (2 * N - 1) / 2
    assert places.mean_density == pytest.approx((2 * N - 1) / 2 / 18 ** 2)
    # the frame at 0 s, everyone at the outlet, is outside the window
    everyone = inflow.measure_run(tank_run(), window=(0.0, 5.0), near=3.0)
    assert everyone.near_outlet == 1.0 and everyone.near_inlet == 0.0
    assert not everyone.notes  # the window's frame is the run's first


def test_persistent_clusters_and_their_distance_from_the_turning_shock():
    places = inflow.measure_run(tank_run(), window=(5.0, 20.0), separation=2.0)
    assert "mean over 10-20 s" in places.shock_flow
    assert len(places.shock) == 1
    np.testing.assert_allclose(places.shock[0][:, 0], 6.0, atol=1e-5)  # the line x = 6 m
    found = {(round(c.x, 6), round(c.y, 6)): c for c in places.clusters}
    assert set(found) == {(8.5, 8.5), (14.5, 4.5), (10.5, 11.5)}  # the blobs' cell centres
    for (x, _), c in found.items():
        assert c.shock_distance == pytest.approx(x - 6.0, abs=1e-5)
        assert c.cells == 1
    assert found[(8.5, 8.5)].share == pytest.approx((390 + 389) / (2 * N - 1))
    assert places.clusters[0] is found[(8.5, 8.5)]  # highest first
    # 5 m apart at least: the blob at (10.5, 11.5) is 3.6 m from the highest, so it joins it
    merged = inflow.measure_run(tank_run(), window=(5.0, 20.0), separation=5.0)
    assert len(merged.clusters) == 2
    big = merged.clusters[0]
    weight = (390 + 389) / 2
    assert big.x == pytest.approx((weight * 8.5 + 100 * 10.5) / (weight + 100))
    assert big.y == pytest.approx((weight * 8.5 + 100 * 11.5) / (weight + 100))
    assert big.shock_distance == pytest.approx(big.x - 6.0, abs=1e-5)
    # the flow of the frame at 0 s, u = 0.01 x: the shock at x = 3 m
    at_zero = inflow.measure_run(tank_run(), window=(5.0, 20.0), separation=2.0,
                               shock_time=0.0)
    assert at_zero.shock_flow == "frame at 0 s"
    assert at_zero.clusters[0].shock_distance == pytest.approx(5.5, abs=1e-5)
    # a denser threshold than the blobs: no cluster
    assert inflow.measure_run(tank_run(), window=(5.0, 20.0), density_factor=1000).clusters == []


def test_no_shock_gives_nan_distances_and_a_note():
    ds = tank_run()
    ds["u"] = ds["u"] * 0
    places = inflow.measure_run(ds, window=(5.0, 20.0))
    assert places.shock == [] and places.clusters
    assert all(np.isnan(c.shock_distance) for c in places.clusters)
    assert any("no turning shock" in note for note in places.notes)
    summary = inflow.summarise([places])
    assert summary["shock_distance"]["median"] is None
    assert summary["shock_distance"]["clusters"] == len(places.clusters)


def test_openings_are_the_cells_the_flow_solver_opens(config_dir):
    cfg = params.load_config(config_dir / "grid2_flow.yaml").updated({
        "flow.inlets": [{"wall": "north", "start": 19.8, "end": 22.0},
                        {"wall": "west", "start": 30.0, "end": 40.0}],
        "flow.outlets": [{"wall": "east", "start": 2.2, "end": 4.4},
                         {"wall": "south", "start": 0.0, "end": 9.0}]})
    grid = Grid.from_config(cfg)
    tank = TankGeometry(grid.size, grid.solid)
    found = inflow.openings(json.loads(cfg.to_json()), tank)
    dx = grid.dx
    for opening, segment in zip(found, [*cfg.flow.inlets, *cfg.flow.outlets]):
        cells = grid.segment_cells(segment)
        along = 0 if segment.wall in ("south", "north") else 1
        np.testing.assert_allclose(opening.faces[:, 0, along], cells * dx)
        np.testing.assert_allclose(opening.faces[:, 1, along], (cells + 1) * dx)
        inner = {"west": dx, "east": 90.0 - dx, "south": dx, "north": 90.0 - dx}[segment.wall]
        np.testing.assert_allclose(opening.faces[:, :, 1 - along], inner)
    # distance to a face: perpendicular in front of it, to its end beside it
    outlet = found[2]
    assert outlet.distance(np.array([[85.0, 3.0]]))[0] == pytest.approx(90 - dx - 85)
    assert outlet.distance(np.array([[90 - dx, 4.39 + 4.0]]))[0] == pytest.approx(
        4.0 + 4.39 - 2 * dx, abs=1e-9)


def test_summary_over_runs_gives_mean_sd_and_pooled_distances():
    runs = [inflow.measure_run(tank_run(), window=w, separation=2.0)
            for w in ((5.0, 20.0), (5.0, 12.0), (15.0, 20.0))]
    summary = inflow.summarise(runs)
    values = [r.near_outlet for r in runs]
    assert summary["runs"] == 3
    assert summary["near_outlet"]["mean"] == pytest.approx(np.mean(values))
    assert summary["near_outlet"]["sd"] == pytest.approx(np.std(values, ddof=1))
    assert summary["near_outlet"]["per_run"] == pytest.approx(values)
    distances = summary["shock_distance"]
    assert distances["clusters"] == 9 and distances["per_run"][0] == pytest.approx(
        [2.5, 8.5, 4.5], abs=1e-5)
    assert (distances["median"], distances["min"], distances["max"]) == pytest.approx(
        (4.5, 2.5, 8.5), abs=1e-5)
    assert inflow.summarise(runs[:1])["near_outlet"]["sd"] is None  # one run: no spread


def test_bad_input_is_named(tmp_path, capsys):
    ds = tank_run()
    with pytest.raises(RunFileError, match="'u'.*no flow"):
        inflow.measure_run(ds.drop_vars(["u"]))
    with pytest.raises(inflow.InflowError, match="window 3600-7200 s holds no frame .*0-20 s"):
        inflow.measure_run(ds)
    with pytest.raises(inflow.InflowError, match="shock time 50 s lies outside"):
        inflow.measure_run(ds, window=(0, 20), shock_time=50)
    with pytest.raises(inflow.InflowError, match="end must come after"):
        inflow.measure_run(ds, window=(20, 10))
    bad = dict(CONFIG, flow={"outlets": [{"wall": "up", "start": 1, "end": 2}]})
    with pytest.raises(RunFileError, match=r"flow.outlets\[0\].wall = 'up'"):
        inflow.measure_run(ds.assign_attrs(config=json.dumps(bad)), window=(0, 20))
    text = tmp_path / "notes.nc"
    text.write_text("not a run\n")
    folder = tmp_path / "empty"
    folder.mkdir()
    done = subprocess.run([sys.executable, "-m", "jelly_sim_node.apps.cli", "inflow",
                           str(text)], capture_output=True, text=True, check=False)
    assert done.returncode == 2, done.stderr  # the entry point: no traceback
    assert done.stderr.startswith("jelly-sim inflow: ")
    assert "notes.nc: not a readable NetCDF run file" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    short = tmp_path / "short.nc"
    tank_run().to_netcdf(short)
    for argv, culprit in (([str(folder)], "empty: a folder without sweep.json"),
                          ([str(tmp_path / "gone.nc")], "gone.nc: no such run file"),
                          ([str(short), "--window", "9", "1"], "9-1 s: its end must come"),
                          ([str(short)], ("window 3600-7200 s holds no frame (the run spans "
                                          "0-20 s)"))):
        assert cli.main(["inflow", *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("jelly-sim inflow: ") and culprit in err
        assert len(err.strip().splitlines()) == 1, err


def test_the_command_groups_a_sweep_by_point(tmp_path, capsys):
    folder = tmp_path / "sweep"
    tasks = []
    for point, behaviour in enumerate(("passive", "all")):
        for run in range(2):
            path = folder / "runs" / f"p{point:03d}" / f"run_{run:02d}.nc"
            path.parent.mkdir(parents=True, exist_ok=True)
            tank_run().to_netcdf(path)
            tasks.append({"point": point, "run": run, "params": {"behaviour": behaviour},
                          "run_file": str(path.relative_to(folder))})
    tasks.append({"point": 1, "run": 2, "params": {"behaviour": "all"},
                  "run_file": "runs/p001/run_02.nc"})  # not run (yet)
    (folder / "sweep.json").write_text(json.dumps({"name": "s", "tasks": tasks}))
    out = tmp_path / "inflow.json"
    argv = ["inflow", str(folder), "--window", "5", "20", "--near", "3", "--json", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr()
    assert "1 of 5 task(s) have no run file" in printed.err
    rows = [line for line in printed.out.splitlines() if line.startswith("| behaviour=")]
    assert len(rows) == 2 + 4  # two ensembles, four runs
    report = json.loads(out.read_text())
    assert set(report["ensembles"]) == {"behaviour=passive", "behaviour=all"}
    one = report["ensembles"]["behaviour=all"]
    expected = inflow.measure_run(tank_run(), window=(5, 20), near=3.0).near_outlet
    assert one["runs"] == 2 and one["near_outlet"]["mean"] == pytest.approx(expected)
    assert one["near_outlet"]["sd"] == pytest.approx(0.0)
    assert len(one["run_files"]) == 2 and one["run_files"][0]["clusters"]
    assert cli.main(argv) == 2  # the JSON exists: not replaced without --overwrite


def test_a_grid2_run_through_the_command(config_dir, tmp_path, capsys):
    run = tmp_path / "grid2.nc"
    assert cli.main(["run", str(config_dir / "grid2_flow.yaml"), "--duration", "20",
                     "--set", "agents.n=64", "--out", str(run), "--quiet"]) == 0
    out = tmp_path / "inflow.json"
    assert cli.main(["inflow", str(run), "--window", "0", "20", "--json", str(out)]) == 0
    assert "| runs given | 1 |" in capsys.readouterr().out
    measured = json.loads(out.read_text())["ensembles"]["runs given"]["run_files"][0]
    with xr.open_dataset(run) as ds:
        x, y = ds["x"].values, ds["y"].values
    quarter = ((x > 45) & (y > 45)).mean(axis=1).mean()
    assert measured["quiet_quarter"] == pytest.approx(quarter)
    assert measured["frames"] == x.shape[0]
    assert measured["openings"] == ["inlet north 19.8-22 m", "outlet east 2.2-4.4 m"]
    for key in inflow.FRACTIONS:
        assert 0.0 <= measured[key] <= 1.0
