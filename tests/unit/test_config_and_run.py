"""Parameters are validated before anything runs; `jelly-sim run` writes a complete,
reproducible NetCDF run file."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from paths import REPO

from jelly_sim_node import params
from jelly_sim_node.apps.cli import main
from jelly_sim_node.physics import stepper

ROOT = REPO
CONFIGS = sorted((ROOT / "config").glob("grid*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_load(path):
    cfg = params.load_config(path)
    assert cfg.tank.cells == 41


def test_defaults_are_the_papers_table_1_on_grid_1():
    cfg = params.Config()
    assert (cfg.swimming.v0, cfg.swimming.v1, cfg.swimming.v2, cfg.swimming.jv) == (
        0.15, 0.5, 0.6, 1.0)
    assert (cfg.bell.omega, cfg.repulsion.interaction_radius) == (7.54, 0.15)
    assert (cfg.noise.lambda_theta, cfg.noise.d_theta, cfg.run.dt) == (5.0, 0.1, 0.01)
    assert (cfg.counter_current.eps_u0, cfg.counter_current.s_u2) == (0.16, 0.03)
    assert (cfg.turbulence.eps_c0, cfg.turbulence.s_c2) == (0.08, 0.005)
    assert (cfg.tracer.c_phi, cfg.tracer.r_s, cfg.agents.n, cfg.tank.size) == (
        0.0083, 1.0, 256, 30.0)
    assert cfg.walls.turning_rate == math.pi  # Appendix A's wall turning


def test_every_leaf_name_is_unique_and_resolvable():
    table = params.parameter_table()
    leaves = [k.split(".")[1] for k in table]
    assert len(leaves) == len(set(leaves))
    for key in table:
        assert params.resolve_key(key.split(".")[1]) == key
    for leaf in ("n", "init_box", "size", "cells", "dt", "v0", "interaction_radius",
                 "lambda_theta", "eps_phi0", "s_phi2", "c_phi", "r_s", "d_phi", "gamma", "rho",
                 "mu", "interval"):
        assert leaf in leaves


def test_unknown_key_is_rejected_with_its_name(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("signaling:\n  eps_phi: 0.3\n")
    with pytest.raises(params.ConfigError, match=r"signaling\.eps_phi.*did you mean 'eps_phi0'"):
        params.load_config(path)
    with pytest.raises(params.ConfigError, match="unknown config key 'bogus'"):
        params.parse_set(["bogus=1"])


def test_wrong_type_and_out_of_range_name_the_key_and_the_range():
    with pytest.raises(params.ConfigError, match=r"agents\.n = 2\.5.*integer"):
        params.Config().updated({"agents.n": 2.5})
    with pytest.raises(params.ConfigError,
                       match=r"signaling\.s_phi2 = 0\.7.*0 <= s_phi2 <= 0\.5"):
        params.Config().updated({"s_phi2": 0.7})
    with pytest.raises(params.ConfigError, match=r"tracer\.d_phi = 'fast'"):
        params.Config().updated({"d_phi": "fast"})
    with pytest.raises(params.ConfigError, match="init_box"):
        params.Config().updated({"init_box": 40.0})
    with pytest.raises(params.ConfigError, match=r"walls\.turning_rate = -1\.0.*0 <= turning"):
        params.Config().updated({"turning_rate": -1.0})


def test_set_accepts_dotted_keys_and_leaf_names():
    updates = params.parse_set(["signaling.eps_phi0=0.32", "n=512", "flow.kind=uniform"])
    assert updates == {"signaling.eps_phi0": 0.32, "agents.n": 512, "flow.kind": "uniform"}
    cfg = params.Config().updated(updates)
    assert cfg.get("eps_phi0") == 0.32 and cfg.agents.n == 512


def test_ros_parameter_file_form_is_accepted(tmp_path):
    path = tmp_path / "node.yaml"
    path.write_text("jelly_sim:\n  ros__parameters:\n    signaling.eps_phi0: 0.5\n"
                    "    agents:\n      n: 100\n")
    cfg = params.load_config(path)
    assert cfg.signaling.eps_phi0 == 0.5 and cfg.agents.n == 100


def run_cli(out: Path, *extra: str) -> xr.Dataset:
    assert main(["run", "--quiet", "--duration", "3", "--out", str(out), *extra]) == 0
    return xr.load_dataset(out)


def test_run_file_has_the_documented_layout(tmp_path):
    ds = run_cli(tmp_path / "run.nc", "--set", "agents.n=64", "--seed", "7")
    assert ds.sizes == {"time": 7, "agent": 64, "y_centre": 41, "x_centre": 41}
    for name in ("x", "y", "theta", "bell_phase"):
        assert ds[name].dims == ("time", "agent")
    for name in ("tracer", "u", "v"):
        assert ds[name].dims == ("time", "y_centre", "x_centre")
    assert ds["solid"].dims == ("y_centre", "x_centre") and ds["solid"].values[0].all()
    # The grid dims are coordinate variables (CF axes), apart from the agents' x and y.
    assert ds["x_centre"].attrs["axis"] == "X" and ds["y_centre"].attrs["axis"] == "Y"
    assert {"x_centre", "y_centre"} <= set(ds.indexes)
    cell = ds.tracer.isel(time=-1).sel(x_centre=15.0, y_centre=7.0, method="nearest")
    assert cell.x_centre == ds.x_centre[20] and cell.y_centre == ds.y_centre[9]
    assert np.allclose(ds["time"], np.arange(7) * 0.5)
    dx = 30.0 / 41
    assert np.allclose(ds["x_centre"], (np.arange(41) + 0.5) * dx)
    assert ds["x"].attrs["units"] == "m" and ds["x_centre"].attrs["units"] == "m"
    cfg = json.loads(ds.attrs["config"])
    assert cfg["agents"]["n"] == 64 and ds.attrs["seed"] == 7
    assert ds.attrs["param.signaling.eps_phi0"] == 0.16
    assert ds.attrs["code_version"]
    assert params.from_dict(cfg) == params.Config().updated({"n": 64, "seed": 7, "duration": 3.0})


def test_bad_set_exits_with_the_key_named_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run.nc"
    assert main(["run", "--quiet", "--set", "signaling.eps_phi0=-1", "--out", str(out)]) == 2
    assert "signaling.eps_phi0" in capsys.readouterr().err
    assert not out.exists()


def test_same_seed_same_output_different_seed_different_output(tmp_path):
    a = run_cli(tmp_path / "a.nc", "--seed", "3")
    b = run_cli(tmp_path / "b.nc", "--seed", "3")
    c = run_cli(tmp_path / "c.nc", "--seed", "4")
    for name in ("x", "y", "theta", "bell_phase", "tracer"):
        assert np.array_equal(a[name].values, b[name].values), name
    assert not np.array_equal(a["x"].values, c["x"].values)


def test_output_is_bit_identical_whatever_the_number_of_threads(tmp_path):
    files = []
    for threads in ("1", "2"):
        out = tmp_path / f"t{threads}.nc"
        env = {**os.environ, "NUMBA_NUM_THREADS": threads, "OMP_NUM_THREADS": threads}
        subprocess.run([sys.executable, "-m", "jelly_sim_node.apps.cli", "run", "--quiet",
                        "--duration", "2", "--out", str(out)], check=True, env=env)
        files.append(xr.load_dataset(out))
    for name in ("x", "y", "theta", "tracer"):
        assert np.array_equal(files[0][name].values, files[1][name].values), name


THREADED_RUN = """
import numba, numpy as np
from jelly_sim_node import params
from jelly_sim_node.physics import stepper
from jelly_sim_node.simulation import Simulation
crowded = {"agents.n": stepper.THREADED_FROM, "tank.size": 12.0, "agents.init_box": 11.4,
           "tracer.c_phi": 0.02}
# A current and a grid of rows shared out too (161 x 161 cells > stepper.ROW_CHUNK_CELLS).
flowing = {"agents.n": stepper.THREADED_FROM, "tank.size": 40.0, "tank.cells": 161,
           "agents.init_box": 38.0, "tracer.c_phi": 0.02, "tracer.d_phi": 0.001,
           "flow.kind": "uniform", "flow.uniform_velocity": [0.03, -0.01]}
for case in (crowded, flowing):
    cfg = params.Config().updated(case)
    runs = []
    # serial; threaded; the two taking turns call by call, as the choice of kernel may
    for threads, modes in ((1, ["serial"]), (2, ["threaded"]), (2, ["threaded", "serial"])):
        numba.set_num_threads(threads)
        sim = Simulation(cfg)
        # odd and even starts: the noise drawn ahead or not
        for call, steps in enumerate((1, 120, 37, 142)):
            sim.step_kernels.mode = modes[call % len(modes)]
            sim.advance(steps)
        runs.append(sim)
    one, *others = runs
    print(*(int(c) for c in one.counters), one.neighbors.count[1] == one.n_agents)
    for other in others:
        assert np.array_equal(one.state, other.state)
        assert np.array_equal(one.tracer, other.tracer)
        assert np.array_equal(one.counters, other.counters)
"""


def test_the_threaded_step_and_the_switching_between_the_two_give_the_serial_steps_bits():
    # Its own process, so that numba has two threads whatever the machine.
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    result = subprocess.run([sys.executable, "-c", THREADED_RUN], capture_output=True,
                            text=True, env=env, check=False)
    assert result.returncode == 0, result.stderr
    closures, resets, builds, crowded = result.stdout.split()[-8:-4]  # the crowded case
    # Bell closures, wall resets and list builds (with re-sorted storage) all on the way, in
    # the crowded repulsion (every agent a member of the Verlet list).
    assert int(closures) > 0 and int(resets) > 0
    assert int(builds) > stepper.SORT_EVERY and crowded == "True"


def test_a_run_cut_into_calls_of_any_length_is_bit_identical():
    from jelly_sim_node.simulation import Simulation

    # Crowded, so that lists are rebuilt and the agents' storage is re-sorted on the way.
    cfg = params.Config().updated({"agents.n": 400, "agents.init_box": 5.0,
                                   "tracer.c_phi": 0.02})
    whole, pieces = Simulation(cfg), Simulation(cfg)
    whole.advance(700)
    for steps in (1, 7, 50, 13, 129, 500):
        pieces.advance(steps)
    assert whole.counters[2] > 3 * stepper.SORT_EVERY  # sorted a few times on the way
    assert not np.array_equal(whole.swarm.slot_agent, np.arange(400))
    assert np.array_equal(whole.state, pieces.state)
    assert np.array_equal(whole.tracer, pieces.tracer)
    assert np.array_equal(whole.counters, pieces.counters)


def test_numerics_never_import_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import jelly_sim_node.simulation, jelly_sim_node.apps.cli, jelly_sim_node.io.run_file\n"
            "import jelly_analysis_node.figures.snapshot, jelly_sim_node.flow.snapshots\n"
            "print('ok')")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=False)
    assert result.returncode == 0, result.stderr


def test_a_run_that_goes_bad_stops_clearly_and_keeps_what_was_written(tmp_path):
    from jelly_sim_node.io.run_file import NetCDFWriter
    from jelly_sim_node.simulation import Simulation, SimulationError

    sim = Simulation(params.Config().updated({"agents.n": 32}))

    def poison(s):
        if s.time >= 2.0:
            s.state[0, 5] = np.nan

    out = tmp_path / "bad.nc"
    with (pytest.raises(SimulationError, match=r"non-finite state at t = 2\.500 s \(1 agents"),
          NetCDFWriter(out, sim) as writer):
        sim.run(duration=5.0, writers=[writer], callbacks=[poison])
    ds = xr.load_dataset(out)
    assert np.allclose(ds["time"], [0.0, 0.5, 1.0, 1.5, 2.0])
    assert np.isfinite(ds["x"].values).all()


def test_kernels_cache_under_a_hash_of_the_sources(tmp_path):
    # numba tracks only each function's own file: a cached stepper must not outlive an edit
    # of model.py, so the cache directory changes with any source of physics/ (and with
    # nothing else: a node's edit must not make every process compile again).
    import shutil

    import jelly_sim_node
    from jelly_sim_node.physics import kernel_cache, stepper

    here = kernel_cache.kernel_cache_dir()
    assert Path(stepper.advance._cache._cache_path).is_relative_to(here)
    copy = tmp_path / "pkg"
    shutil.copytree(Path(jelly_sim_node.__file__).parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    assert kernel_cache.kernel_cache_dir(copy) == here
    node = copy / "ros" / "sim_node.py"
    node.write_text(node.read_text() + "\n# an edit\n")
    assert kernel_cache.kernel_cache_dir(copy) == here
    model = copy / "physics" / "model.py"
    model.write_text(model.read_text() + "\n# an edit\n")
    assert kernel_cache.kernel_cache_dir(copy) != here


def test_importing_the_packages_changes_nothing(tmp_path):
    # No cache clean-up, no numba setting, no matplotlib backend at import: a notebook that
    # imports the library keeps its own settings.
    import os
    import subprocess
    import sys

    stale = tmp_path / "jelly-twin" / "numba" / "jelly_sim_node-0000000000000000"
    stale.mkdir(parents=True)
    os.utime(stale, (0, 0))
    code = ("import matplotlib, numba; b = matplotlib.get_backend(); "
            "import jelly_sim_node, jelly_analysis_node; "
            "from jelly_sim_node import Simulation, load_config; "
            "from jelly_analysis_node import SwarmStatistics, load_tracks; "
            "import jelly_analysis_node.figures.panels, jelly_analysis_node.figures.snapshot; "
            "assert matplotlib.get_backend() == b, matplotlib.get_backend(); "
            "assert not numba.config.CACHE_DIR, numba.config.CACHE_DIR")
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path), "MPLBACKEND": "svg"}
    env.pop("NUMBA_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert stale.exists()


def test_every_compiled_kernel_names_its_floating_point_flags():
    # numba compiles a kernel first met as a callee with its caller's fastmath flags unless it
    # sets its own, and caches that: results would then depend on which kernel a fresh
    # install happened to compile first. Inlined helpers take their caller's, as intended.
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import jelly_analysis_node
    import jelly_sim_node

    unflagged, kernels = [], 0
    for package in (jelly_sim_node, jelly_analysis_node):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            source = Path(importlib.util.find_spec(info.name).origin).read_text()
            if "numba" not in source:
                continue
            module = importlib.import_module(info.name)
            for name, obj in vars(module).items():
                if isinstance(obj, CPUDispatcher) and obj.__module__ == info.name:
                    kernels += 1
                    options = obj.targetoptions
                    if options.get("inline") != "always" and "fastmath" not in options:
                        unflagged.append(f"{info.name}.{name}")
    assert kernels > 40
    assert not unflagged, f"kernels without explicit fastmath: {unflagged}"


def test_writers_and_callbacks_fire_on_their_own_schedules_in_order():
    from jelly_sim_node.simulation import IterationInterval, Simulation, TimeInterval

    sim = Simulation(params.Config().updated({"agents.n": 32}))
    fired = []

    class Writer:
        def write(self, frame):
            fired.append(("frames", round(frame.time, 9)))

    sim.add_writer(Writer(), name="frames")  # default: output.interval, 0.5 s
    sim.add_callback(lambda s: fired.append(("fast", round(s.time, 9))), TimeInterval(0.2),
                     name="fast")
    sim.add_callback(lambda s: fired.append(("steps", round(s.time, 9))),
                     IterationInterval(30), name="steps")
    sim.run_until(1.0)
    assert fired == [("frames", 0.0), ("fast", 0.0), ("steps", 0.0), ("fast", 0.2),
                     ("steps", 0.3), ("fast", 0.4), ("frames", 0.5), ("fast", 0.6),
                     ("steps", 0.6), ("fast", 0.8), ("steps", 0.9), ("frames", 1.0),
                     ("fast", 1.0)]
    assert sim.step_count == 100
    fired.clear()
    sim.run_until(1.0)  # nothing left to do, nothing fired twice
    assert fired == []
    sim.reset()  # a new episode: everything is due again at t = 0
    sim.run(0.2, callbacks=[lambda s: fired.append(("once", round(s.time, 9)))])
    assert fired == [("frames", 0.0), ("fast", 0.0), ("steps", 0.0), ("once", 0.0),
                     ("fast", 0.2)]


def test_a_run_cut_into_run_until_pieces_is_bit_identical_to_one_run():
    from jelly_sim_node.simulation import Simulation, TimeInterval

    cfg = params.Config().updated({"agents.n": 200, "agents.init_box": 5.0,
                                   "tracer.c_phi": 0.02})
    runs = []
    for ends in ([6.0], [0.37, 0.37, 1.0, 2.93, 2.94, 6.0]):
        sim = Simulation(cfg)
        times = []
        sim.add_callback(lambda s, times=times: times.append(s.step_count), TimeInterval(0.7))
        for end in ends:
            sim.run_until(end)
        runs.append((sim, times))
    (whole, whole_times), (pieces, pieces_times) = runs
    assert whole_times == pieces_times == list(range(0, 600, 70))
    assert np.array_equal(whole.state, pieces.state)
    assert np.array_equal(whole.tracer, pieces.tracer)
    assert np.array_equal(whole.counters, pieces.counters)


def test_a_schedule_off_the_time_step_is_an_error_naming_it():
    import math

    from jelly_sim_node.simulation import IterationInterval, Simulation, TimeInterval

    sim = Simulation(params.Config().updated({"agents.n": 8}))
    with pytest.raises(ValueError, match=r"callback 'publish'.* = 0\.015 s must be a whole "
                                         r"number of run\.dt = 0\.01 s"):
        sim.add_callback(print, TimeInterval(0.015), name="publish")
    with pytest.raises(ValueError, match=r"writer 'Writer'.* = 0\.5 steps must be a whole"):
        sim.add_writer(type("Writer", (), {"write": print})(), IterationInterval(0.5))
    with pytest.raises(ValueError, match="output.interval"):
        Simulation(params.Config().updated({"agents.n": 8, "output.interval": 0.255}))
    with pytest.raises(ValueError, match="wall_time_limit"):
        sim.run_until(math.inf)
    sim.run_until(math.inf, wall_time_limit=0.0)  # returns at the first due time
    assert sim.time == pytest.approx(0.5)


def test_a_run_file_of_the_earlier_layout_is_read_into_todays(repo_root):
    from jelly_analysis_node.run_files import open_run, run_tank, run_variable

    path = repo_root / "tests" / "fixtures" / "before_restructure" / "quiescent.nc"
    with xr.open_dataset(path) as raw:
        assert raw["tracer"].dims == ("time", "y", "x")  # the grid dims of the earlier files
    with open_run(path) as ds:
        assert ds["tracer"].dims == ("time", "y_centre", "x_centre")
        assert ds["x"].dims == ("time", "agent") and "x" in ds.data_vars
        size, solid = run_tank(ds)
        assert size == 15.0 and solid.shape == (21, 21)
        tracer = run_variable(ds, "tracer").values
        with xr.open_dataset(path) as raw:
            np.testing.assert_array_equal(tracer, raw["tracer"].values)
