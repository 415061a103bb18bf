"""Bad input is refused before anything runs, with one line naming the culprit: non-finite and
meaningless parameter values, obstacles that do not fit, config files that cannot be read,
scientific notation read as a number, an interrupted run, a run file without frames, and
coordinates beyond float32 on the wire."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
import xarray as xr
from paths import REPO

from jelly_msgs_py import conversions as cv
from jelly_sim_node import params
from jelly_sim_node.apps.cli import main
from jelly_sim_node.physics.grid import Grid

FLOAT_KEYS = [k for k, m in params.parameter_table().items() if m["type"] is float]


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan], ids=["inf", "-inf", "nan"])
def test_no_float_parameter_takes_a_non_finite_value(value):
    assert len(FLOAT_KEYS) > 30
    for key in FLOAT_KEYS:
        with pytest.raises(params.ConfigError, match=rf"{key} = .*finite number"):
            params.Config().updated({key: value})
    for key, bad in (("flow.uniform_velocity", [value, 0.0]),
                     ("tank.obstacles", [[1.0, 1.0, value, 2.0]])):
        with pytest.raises(params.ConfigError, match="finite number"):
            params.Config().updated({key: bad})


def test_values_that_make_a_run_meaningless_are_refused_with_the_reason():
    cfg = params.Config()
    with pytest.raises(params.ConfigError, match=r"bell.omega \* run.dt = 3\.2 rad per step"):
        cfg.updated({"omega": 320.0})
    with pytest.raises(params.ConfigError, match=r"m per step exceeds the cell edge"):
        cfg.updated({"v0": 80.0})  # 0.8 m per step, dx = 0.73 m
    with pytest.raises(params.ConfigError, match=r"m per step exceeds the cell edge"):
        cfg.updated({"flow.kind": "uniform", "flow.uniform_velocity": [100.0, 0.0]})
    with pytest.raises(params.ConfigError, match=r"interaction_radius = 20 m exceeds half"):
        cfg.updated({"interaction_radius": 20.0})
    with pytest.raises(params.ConfigError, match=r"run.duration = 1000000000.0: .*<= 10000000"):
        cfg.updated({"duration": 1e9})
    cfg.updated({"omega": 300.0, "v0": 50.0, "interaction_radius": 15.0})  # still resolved


def test_obstacles_outside_the_tank_reversed_or_between_cell_centres_are_config_errors():
    cfg = params.Config()  # 30 m, 41 cells: dx = 0.732 m
    for obstacle, reason in (([40.0, 40.0, 50.0, 50.0], "reaches outside the tank"),
                             ([-1.0, 2.0, 3.0, 4.0], "reaches outside the tank"),
                             ([5.0, 5.0, 2.0, 8.0], "x0 < x1 and y0 < y1"),
                             ([2.0, 2.0, 2.1, 2.1], "holds no cell centre")):
        with pytest.raises(params.ConfigError, match=rf"tank.obstacles\[0\] = .*{reason}"):
            cfg.updated({"tank.obstacles": [obstacle]})
    # A valid one: exactly the cells whose centres lie inside, as documented.
    grid = Grid.from_config(cfg.updated({"tank.obstacles": [[10.0, 5.0, 12.0, 6.0]]}))
    centres = (np.arange(41) + 0.5) * 30.0 / 41
    cols = np.flatnonzero((centres >= 10.0) & (centres <= 12.0))
    rows = np.flatnonzero((centres >= 5.0) & (centres <= 6.0))
    extra = grid.solid & ~Grid.from_config(cfg).solid
    assert sorted(zip(*np.nonzero(extra))) == [(r, c) for r in rows for c in cols]


def test_an_obstacle_that_fills_the_start_box_is_a_config_error_and_a_partial_one_runs():
    cfg = params.Config().updated({"agents.n": 64, "agents.init_box": 10.0})
    with pytest.raises(params.ConfigError, match=r"leave 0% of the start box .* cannot be "
                                                 r"placed"):
        cfg.updated({"tank.obstacles": [[9.0, 9.0, 21.0, 21.0]]})
    with pytest.raises(params.ConfigError, match="start box"):  # 10 % free
        cfg.updated({"tank.obstacles": [[10.0, 10.0, 20.0, 19.0]]})
    from jelly_sim_node.simulation import Simulation

    half = cfg.updated({"tank.obstacles": [[9.0, 9.0, 15.0, 21.0]]})
    sim = Simulation(half)
    assert not sim.grid.in_solid(sim.state[0], sim.state[1]).any()


def _cli(capsys, *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize("command", ["run", "config", "sweep"])
def test_a_config_that_is_missing_a_directory_or_binary_is_one_line_and_status_2(
        tmp_path, capsys, command):
    garbage = tmp_path / "garbage.yaml"
    garbage.write_bytes(bytes(range(256)) * 4)
    extra = {"run": ["--out", str(tmp_path / "r.nc")], "config": [],
             "sweep": ["--out", str(tmp_path / "sweep")]}[command]
    for path, reason in ((tmp_path / "missing.yaml", "no such"), (tmp_path, "directory"),
                         (garbage, "not")):
        code, err = _cli(capsys, command, str(path), *extra)
        assert code == 2 and reason in err and len(err.strip().splitlines()) == 1, err
        assert str(path) in err and "Traceback" not in err
    assert not (tmp_path / "r.nc").exists()


def test_a_flow_file_that_does_not_exist_is_found_at_load(tmp_path, capsys):
    cfg = tmp_path / "flow.yaml"
    cfg.write_text(f"flow:\n  kind: file\n  file: {tmp_path / 'nope.nc'}\n")
    with pytest.raises(params.ConfigError, match=r"flow.file = .*nope.nc.*no such file"):
        params.load_config(cfg)
    code, err = _cli(capsys, "config", str(cfg))
    assert code == 2 and "nope.nc" in err


def test_scientific_notation_without_a_dot_is_a_number_in_files_and_set(tmp_path):
    path = tmp_path / "sci.yaml"
    path.write_text("tracer:\n  d_phi: 1e-4\n  gamma: 2E-3\nrun:\n  duration: 1e3\n"
                    "signaling:\n  eps_phi0: 1.6e-1\n")
    cfg = params.load_config(path, params.parse_set(["c_phi=5e-3", "s_u1=4e2"]))
    assert (cfg.tracer.d_phi, cfg.tracer.gamma, cfg.run.duration) == (1e-4, 2e-3, 1000.0)
    assert (cfg.signaling.eps_phi0, cfg.tracer.c_phi, cfg.counter_current.s_u1) == (
        0.16, 5e-3, 400.0)
    assert params.parse_yaml("[1e, e5, 1_000, 3]") == ["1e", "e5", 1000, 3]  # as before


def test_sigint_during_a_run_is_one_line_and_keeps_the_frames_written(tmp_path):
    out, partial = tmp_path / "long.nc", tmp_path / "long.partial.nc"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        str(REPO / "src" / p) for p in ("jelly_sim_node", "jelly_analysis_node",
                                        "jelly_msgs_py"))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "jelly_sim_node.apps.cli", "run", "--quiet", "--duration",
         "100000", "--set", "agents.n=16", "--set", "output.interval=0.05", "--out", str(out)],
        env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300  # a fresh install compiles first
        while not (partial.exists() and partial.stat().st_size > 0) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)  # some frames past the first
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    expected = (f"jelly-sim run: interrupted; {partial} keeps the frames written so far "
                f"({out} untouched)")
    assert err.strip().splitlines() == [expected]
    assert not out.exists()
    with xr.open_dataset(partial) as ds:
        assert ds.sizes["time"] >= 1 and np.isfinite(ds["x"].values).all()


def test_a_ctrl_c_while_numba_compiles_waits_for_the_compiler_and_leaves_it_working():
    import numba
    from numba.core.compiler_lock import global_compiler_lock

    from jelly_sim_node.apps.interrupts import interrupts_held_while_compiling

    before = signal.getsignal(signal.SIGINT)
    waited = False
    with interrupts_held_while_compiling():
        # global_compiler_lock: what numba holds while it compiles
        with pytest.raises(KeyboardInterrupt), global_compiler_lock:
            signal.raise_signal(signal.SIGINT)
            add_one = numba.njit(lambda x: x + 1)
            assert add_one(1) == 2  # compiled with the interrupt waiting
            waited = True
        assert waited and add_one(2) == 3
        with pytest.raises(KeyboardInterrupt):  # outside the compiler, at once
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before


def test_analyze_of_a_run_file_without_frames_is_a_clear_error(tmp_path, capsys):
    from jelly_analysis_node.run_files import run_dataset

    empty = tmp_path / "empty.nc"
    run_dataset(np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0), size=30.0).to_netcdf(empty)
    code, err = _cli(capsys, "analyze", str(empty), "--out", str(tmp_path / "m.nc"))
    assert code == 2 and "holds no frames" in err and "Traceback" not in err


def test_coordinates_beyond_float32_go_on_the_wire_as_nan():
    positions = np.array([[1e39, 2.0], [3.0, -1e300], [4.0, 5.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning either
        msg = cv.agents_to_cloud(positions, theta=[0.0, 1e40, 1.0])
    a = cv.cloud_to_agents(msg)
    assert np.isnan(a.positions[:2]).all() and a.positions[2].tolist() == [4.0, 5.0]
    assert np.isnan(a.theta[1]) and a.theta[2] == np.float32(1.0) and not msg.is_dense
    assert cv.float32_overflow(positions).tolist() == [[True, False], [False, True],
                                                       [False, False]]
    assert not cv.float32_overflow([np.inf, np.nan, 3.4e38]).any()
