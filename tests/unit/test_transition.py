"""Locating a regime change along a scan: the crossing recovers a known transition from noisy
runs, its interval covers it, ends that do not differ give no transition, and the command
reads a sweep's results and refuses what it cannot use."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from jelly_analysis_node.statistics.transition import crossing, locate
from jelly_sim_node.apps import cli

GAMMA = np.round(np.arange(0.0014, 0.00321, 0.0002), 6)


def noisy_step(x, centre, width, low, high, runs, noise, rng):
    """Per-run values of a logistic step from ``low`` to ``high`` centred on ``centre``."""
    mean = low + (high - low) / (1 + np.exp(-(x - centre) / width))
    return mean[:, None] + noise * rng.standard_normal((x.size, runs))


def test_crossing_interpolates_between_the_points():
    x = np.array([0.0, 1.0, 2.0, 3.0])
    assert crossing(x, np.array([0.0, 0.2, 0.8, 1.0])) == pytest.approx(1.5)
    assert crossing(x, np.array([1.0, 0.9, 0.25, 0.0])) == pytest.approx(1 + 0.4 / 0.65)
    assert np.isnan(crossing(x, np.ones(4)))


@pytest.mark.parametrize("centre", [0.0019, 0.0025])
def test_a_known_transition_is_recovered_within_its_interval(centre):
    rng = np.random.default_rng(3)
    hits, widths = 0, []
    for trial in range(20):
        runs = noisy_step(GAMMA, centre, 0.0001, 0.1, 0.9, 4, 0.08, rng)
        t = locate(GAMMA, runs, samples=400, seed=trial)
        assert t.resolved and t.low <= t.at <= t.high
        assert t.first_value == pytest.approx(0.1, abs=0.15)
        hits += t.low <= centre <= t.high
        widths.append(t.high - t.low)
    assert hits >= 14  # 4 runs a point: the interval covers the truth in ~84 % of scans
    assert np.median(widths) < 0.0006  # and is narrower than the scan


def test_ends_that_do_not_differ_give_no_transition():
    rng = np.random.default_rng(4)
    t = locate(GAMMA, 0.5 + 0.1 * rng.standard_normal((GAMMA.size, 4)), samples=400)
    assert not t.resolved and np.isnan(t.low) and np.isnan(t.high)


def test_bad_scans_are_refused():
    with pytest.raises(ValueError, match="increase"):
        locate(GAMMA[::-1], np.zeros((GAMMA.size, 2)))
    with pytest.raises(ValueError, match="points >= 3"):
        locate(GAMMA[:2], np.zeros((2, 2)))
    runs = np.zeros((GAMMA.size, 2))
    runs[3] = np.nan
    with pytest.raises(ValueError, match="at least one finite run"):
        locate(GAMMA, runs)


@pytest.fixture
def results(tmp_path):
    """A results file shaped like a sweep's: (deposit_cutoff, gamma, run), one missing run."""
    rng = np.random.default_rng(5)
    r_min = np.stack([noisy_step(GAMMA, c, 0.0001, 0.1, 0.9, 4, 0.05, rng)
                      for c in (0.0018, 0.0026)])
    done = np.ones_like(r_min, dtype=np.int8)
    done[0, 2, 1] = 0
    r_min[0, 2, 1] = 50.0  # an unfinished run's value is not used
    ds = xr.Dataset({"R_min_run": (("deposit_cutoff", "gamma", "run"), r_min),
                     "done": (("deposit_cutoff", "gamma", "run"), done)},
                    coords={"deposit_cutoff": [1.0, 4.0], "gamma": GAMMA, "run": np.arange(4)},
                    attrs={"axes": '["deposit_cutoff", "gamma"]'})
    path = tmp_path / "results.nc"
    ds.to_netcdf(path)
    return path


def test_the_command_gives_one_crossing_per_value_of_the_other_axes(results, tmp_path, capsys):
    out = tmp_path / "t.json"
    assert cli.main(["transition", str(results), "--over", "gamma", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "| deposit_cutoff | gamma at crossing |" in table and table.count("\n") == 4
    rows = json.loads(out.read_text())
    assert [r["deposit_cutoff"] for r in rows] == [1.0, 4.0]
    for row, centre in zip(rows, (0.0018, 0.0026)):
        assert row["resolved"] and row["low"] <= centre <= row["high"]
    assert rows[0]["runs"] == 3 and max(rows[0]["means"]) < 1.0
    assert cli.main(["transition", str(results), "--over", "gamma", "--json", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_a_sweep_still_running_gives_the_combinations_it_has(results, capsys):
    with xr.open_dataset(results) as ds:
        partial = ds.load()
    partial["done"][1] = 0  # the second cut has not started
    path = results.with_name("partial.nc")
    partial.to_netcdf(path)
    assert cli.main(["transition", str(path), "--over", "gamma"]) == 0
    captured = capsys.readouterr()
    assert captured.out.count("\n") == 3 and "| 1 |" in captured.out
    assert "deposit_cutoff=4: no finished run yet, left out" in captured.err
    partial["done"][0, -2:] = 0  # nor the first cut's last two points
    partial.to_netcdf(path)
    assert cli.main(["transition", str(path), "--over", "gamma"]) == 0
    captured = capsys.readouterr()
    assert "gamma = 0.003, 0.0032: no finished run yet, left out" in captured.err
    assert "| 1 |" in captured.out


@pytest.mark.parametrize("flags, message", [
    (["--over", "eps_phi0"], "it needs 'eps_phi0' and 'run'"),
    (["--over", "gamma", "--metric", "R_mean"], "no variable 'R_mean'; per-run measures along"),
    (["--over", "gamma", "--level", "1.5"], "--level 1.5: expected a fraction"),
])
def test_the_command_names_what_it_cannot_use(results, capsys, flags, message):
    assert cli.main(["transition", str(results), *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_the_command_refuses_a_file_that_is_not_results(tmp_path, capsys):
    bad = tmp_path / "results.nc"
    bad.write_text("not netcdf")
    assert cli.main(["transition", str(bad), "--over", "gamma"]) == 2
    assert "not a readable results file" in capsys.readouterr().err


def test_a_log_spaced_scan_is_interpolated_in_log_x():
    x = np.array([0.01, 0.04, 0.16, 0.64])
    runs = np.array([[1.0, 1.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    assert locate(x, runs, samples=10).at == pytest.approx(0.1)  # half way in x
    assert locate(x, runs, samples=10, log_axis=True).at == pytest.approx(0.08)  # in log x
    with pytest.raises(ValueError, match="positive"):
        locate(x - 0.01, runs, log_axis=True)
