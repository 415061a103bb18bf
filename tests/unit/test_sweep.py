"""`jelly-sim sweep`: sweep files validated with the bad key named, deterministic seeds, a tiny
sweep end to end on a loopback LocalCluster (a failing task reported, the others done),
results checked against the per-run files, resume after the sweep is killed mid-task, and
outputs independent of the order the tasks run in."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import xarray as xr
from paths import REPO

from jelly_analysis_node import analyze as an
from jelly_analysis_node.run_files import open_run
from jelly_sim_node.apps import sweep as sw

ROOT = REPO
GRID1 = str(ROOT / "config" / "grid1_quiescent.yaml")

# 48 agents in a 16 m square, 8 s: about a second per task, every statistic defined.
TINY = {
    "name": "tiny",
    "base": GRID1,
    "set": {"agents.n": 48, "agents.init_box": 16.0},
    "grid": {
        "eps_phi0": [0.04, 0.64],
        "behaviour": {"plain": {}, "broken": {"flow.kind": "file",
                                              "flow.file": "/nonexistent/flow.nc"}},
    },
    "runs": 2,
    "duration": 8.0,
    "analysis": {"csd_window": [2, 8], "windows": {"onset": [0, 2]}},
    "snapshots": [4],
}


def tiny(**changes) -> dict:
    data = copy.deepcopy(TINY)
    data.update(changes)
    return data


@pytest.fixture(scope="module")
def cluster():
    """One loopback LocalCluster for the module (workers are slow to start)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, env=dict(sw.WORKER_ENV), silence_logs=40,
                      **sw.LOOPBACK_HTTP) as c:
        yield c.scheduler_address


@pytest.fixture(scope="module")
def finished(cluster, tmp_path_factory):
    """The tiny sweep run once through `--scheduler ADDRESS`: (sweep, out, report, log)."""
    out = tmp_path_factory.mktemp("tiny")
    sweep = sw.parse_sweep(tiny())
    lines: list[str] = []
    report = sw.run_sweep(sweep, out, scheduler=cluster, progress=False, log=lines.append,
                          point_files=True)
    return sweep, out, report, "\n".join(lines)


# -- sweep files --------------------------------------------------------------------------------

@pytest.mark.parametrize("change, words", [
    ({"grdi": {}}, ["'grdi'", "did you mean 'grid'"]),
    ({"grid": {"eps_ph0": [0.1]}}, ["grid.eps_ph0", "eps_phi0"]),
    ({"grid": {"s_phi2": [0.1, 0.7]}}, ["grid.s_phi2 = 0.7", "s_phi2 <= 0.5"]),
    ({"grid": {"eps_phi0": []}}, ["grid.eps_phi0", "non-empty list"]),
    ({"grid": {"eps_phi0": [0.1, 0.1]}}, ["grid.eps_phi0", "repeated"]),
    ({"grid": {"seed": [1, 2]}}, ["grid.seed", "run.seed"]),
    ({"grid": {"mode": {"a": {"gama": 0.1}}}}, ["grid.mode.a.gama", "gamma"]),
    ({"grid": {"run": {"a": {}}}}, ["'run' is reserved"]),
    ({"grid": {"eps_phi0": [0.1], "mode": {"a": {"eps_phi0": 0.2}}}},
     ["signaling.eps_phi0", "axis 'eps_phi0'", "axis 'mode'"]),
    ({"set": {"eps_phi0": 0.3}}, ["set", "signaling.eps_phi0", "also swept"]),
    ({"set": {"duration": 5}}, ["set.duration", "run.duration"]),
    ({"set": {"n": 2.5}}, ["agents.n = 2.5", "integer"]),
    ({"runs": 0}, ["runs = 0", "positive integer"]),
    ({"runs": 1.5}, ["runs = 1.5"]),
    ({"duration": -1}, ["duration = -1"]),
    ({"base": "nowhere.yaml"}, ["base = 'nowhere.yaml'", "no such config file"]),
    ({"analysis": {"csd_windw": [0, 1]}}, ["analysis.csd_windw", "csd_window"]),
    ({"analysis": {"csd_window": [5, 1]}}, ["analysis.csd_window", "t0 <= t1"]),
    ({"analysis": {"stride": 0}}, ["analysis.stride = 0"]),
    ({"run_files": "delete"}, ["run_files = 'delete'", "'keep' or 'drop'"]),
    ({"name": "two words"}, ["name = 'two words'"]),
])
def test_sweep_file_errors_name_the_bad_key(change, words):
    with pytest.raises(sw.SweepError) as err:
        sw.parse_sweep(tiny(**change))
    for word in words:
        assert word in str(err.value), str(err.value)


def test_missing_keys_and_quick_block_are_checked(tmp_path):
    data = tiny()
    del data["runs"]
    with pytest.raises(sw.SweepError, match="missing required key 'runs'"):
        sw.parse_sweep(data)
    with pytest.raises(sw.SweepError, match="--quick needs a 'quick:' block"):
        sw.parse_sweep(tiny(), quick=True)
    with pytest.raises(sw.SweepError, match="quick.runz: unknown key"):
        sw.parse_sweep(tiny(quick={"runz": 1}), quick=True)
    quick = sw.parse_sweep(tiny(quick={"runs": 1, "duration": 3, "analysis": {"stride": 2}}),
                           quick=True)
    assert (quick.runs, quick.duration, quick.analysis.stride) == (1, 3.0, 2)
    assert quick.analysis.csd_window == (2.0, 8.0)  # analysis is merged, not replaced
    assert any("snapshots after the end" in n for n in quick.notes)
    path = tmp_path / "bad.yaml"
    path.write_text("name: [unclosed\n")
    assert sw.main([str(path), "--out", str(tmp_path / "o")]) == 2


def test_seeds_are_a_function_of_the_sweep_and_the_task_alone():
    a, b = sw.parse_sweep(tiny()), sw.parse_sweep(tiny())
    seeds = [t.seed for t in a.tasks("x")]
    assert seeds == [t.seed for t in b.tasks("elsewhere")]
    assert len(set(seeds)) == len(seeds) and all(0 <= s < 2**63 for s in seeds)
    more = sw.parse_sweep(tiny(runs=3))
    assert {(t.point, t.run): t.seed for t in more.tasks("x")} | {
        (t.point, t.run): t.seed for t in a.tasks("x")} == {
        (t.point, t.run): t.seed for t in more.tasks("x")}  # more runs keep the old seeds
    assert sw.parse_sweep(tiny(name="other")).seed(0, 0) != a.seed(0, 0)
    assert sw.parse_sweep(tiny(quick={"runs": 1}), quick=True).seed(0, 0) != a.seed(0, 0)
    task = a.tasks("x")[5]
    assert json.loads(task.config)["run"]["seed"] == task.seed
    assert json.loads(task.config)["run"]["duration"] == 8.0


def test_paper_sweep_files_and_their_quick_variants_validate():
    files = sorted((ROOT / "sweeps").glob("*.yaml"))
    assert {f.stem for f in files} >= {"exp1_eps_phi0", "exp1_sphi2_dphi", "exp2_gamma",
                                       "exp3_behaviours", "exp3_eps_phi0"}
    for f in files:
        full, quick = sw.load_sweep(f), sw.load_sweep(f, quick=True)
        assert quick.runs <= full.runs and quick.duration < full.duration
        assert len(quick.tasks("x")) <= 8
    gamma = sw.load_sweep(ROOT / "sweeps" / "exp2_gamma.yaml")
    cutoff, rates = gamma.axes
    assert cutoff.values == (1.0, 4.0)  # the paper's deposit cut, and a wide one
    assert rates.values[0] == 0.0014 and rates.values[-1] == 0.0032
    assert max(abs(d - 0.0002) for d in np.diff(rates.values)) < 1e-12  # Gamma steps 0.0002
    assert (gamma.runs, gamma.duration, gamma.base.agents.n) == (4, 7200.0, 1024)


# -- a tiny sweep on a LocalCluster ---------------------------------------------------------------

def test_tiny_sweep_runs_end_to_end_and_reports_the_failed_tasks(finished):
    _, out, report, log = finished
    assert report.total == 8 and len(report.completed) == 4 and len(report.failed) == 4
    for f in report.failed:
        assert f["params"]["behaviour"] == "broken"
        assert "FileNotFoundError" in f["error"] and "/nonexistent/flow.nc" in f["error"]
    assert "behaviour=broken" in log and "seed" in log
    assert len(json.loads((out / "failures.json").read_text())) == 4
    assert json.loads((out / "sweep.json").read_text())["name"] == "tiny"
    with xr.open_dataset(out / "results.nc") as res:
        assert res["R_run"].dims == ("eps_phi0", "behaviour", "run", "time")
        assert list(res["behaviour"].values) == ["plain", "broken"]
        assert res["done"].sel(behaviour="plain").values.all()
        assert not res["done"].sel(behaviour="broken").values.any()
        assert np.isnan(res["R_min"].sel(behaviour="broken")).all()
        assert np.isfinite(res["R_min"].sel(behaviour="plain")).all()
        for name in ("mean_cluster_size_window", "mean_cluster_size_window_onset",
                     "mean_cluster_size_window_run", "csd_onset", "snap_x", "snap_tracer"):
            assert name in res
        assert list(res["snapshot"].values) == ["t=4", "tau_R", "final"]
    assert not list(out.glob("runs/*/*.partial"))


def test_results_agree_with_the_per_run_files(finished):
    sweep, out, _, _ = finished
    res = xr.open_dataset(out / "results.nc").load()
    for eps in (0.04, 0.64):
        point = res.sel(eps_phi0=eps, behaviour="plain")
        tasks = [t for t in sweep.tasks(out)
                 if t.params == {"eps_phi0": eps, "behaviour": "plain"}]
        assert [t.run for t in tasks] == [0, 1]
        runs = []
        for t in tasks:
            with open_run(t.run_file) as ds:
                assert int(ds.attrs["seed"]) == t.seed == int(point["task_seed"][t.run])
                r = an.analyze_run(ds, source=t.run_file, cluster_radius=0.5)
                runs.append(r)
                for name in ("R", "hex", "tracer_ratio", "mean_cluster_size", "R_voronoi"):
                    np.testing.assert_allclose(point[f"{name}_run"].values[t.run],
                                               r.series[name], rtol=1e-12)
                k = int(np.argmin(np.abs(ds["time"].values - 4.0)))
                np.testing.assert_array_equal(point["snap_x"].values[t.run, 0],
                                              ds["x"].values[k])
                np.testing.assert_array_equal(point["snap_tracer"].values[t.run, -1],
                                              ds["tracer"].values[-1])
        direct = an.combine_runs(runs, cluster_radius=0.5, csd_window=(2.0, 8.0))
        for name in ("R_smooth", "hex_smooth", "R_min", "tau_R", "hex_max",
                     "tracer_ratio_max", "mean_cluster_size_window",
                     "mean_cluster_size_window_std", "cluster_size_p95_window"):
            np.testing.assert_allclose(point[name].values, direct[name].values, rtol=1e-12,
                                       err_msg=name)
        csd = point["csd"].values[: direct.sizes["cluster_size"]]
        np.testing.assert_allclose(csd, direct["csd"].values, rtol=1e-12)
        assert np.all(point["csd"].values[direct.sizes["cluster_size"]:] == 0)
        # rho_c(K, t), run-averaged, gathered as combine_runs makes it; over the bins that
        # tile a window (0.5 s bins: one frame each here) it averages to that window's csd
        width = direct.sizes["cluster_size"]
        assert res["csd_over_time"].dims == ("eps_phi0", "behaviour", "csd_time",
                                             "cluster_size")
        np.testing.assert_allclose(point["csd_over_time"].values[:, :width],
                                   direct["csd_over_time"].values, rtol=1e-12)
        rho, samples = point["csd_over_time"], point["csd_time_samples"]
        for name, (t0, t1) in (("csd", (2.0, 8.0)), ("csd_onset", (0.0, 2.0))):
            inside = (point["csd_time"] >= t0) & (point["csd_time"] <= t1)
            mean = (rho * samples)[inside].sum("csd_time") / samples[inside].sum()
            np.testing.assert_allclose(mean, point[name], rtol=1e-12, atol=1e-15,
                                       err_msg=name)
        with xr.open_dataset(tasks[0].metrics_file) as task_file:  # per task: the one run
            np.testing.assert_allclose(
                task_file["csd_over_time"].values,
                an.combine_runs(runs[:1], cluster_radius=0.5)["csd_over_time"].values)
        onset = np.mean([np.mean(r.series["mean_cluster_size"][r.times <= 2.0]) for r in runs])
        assert float(point["mean_cluster_size_window_onset"]) == pytest.approx(onset)
        # the point's ensemble file is what `jelly-sim analyze` would write for these runs
        with xr.open_dataset(out / "runs" / tasks[0].metrics_file.split("/")[-2]
                             / "metrics.nc") as m:
            np.testing.assert_allclose(m["R_smooth"].values, direct["R_smooth"].values)


def test_outputs_do_not_depend_on_the_order_tasks_run_in(finished, tmp_path):
    sweep, out, _, _ = finished
    ok = [t for t in sweep.tasks(out) if t.params["behaviour"] == "plain"]
    mine = [t for t in sweep.tasks(tmp_path) if t.params["behaviour"] == "plain"]
    for t in reversed(mine):  # in this process, the other way round
        assert sw.run_task(t)["status"] == "run"
    for a, b in zip(ok, mine):
        assert a.seed == b.seed
        with netCDF4.Dataset(a.run_file) as da, netCDF4.Dataset(b.run_file) as db:
            for name in ("x", "y", "theta", "tracer"):
                np.testing.assert_array_equal(da[name][:], db[name][:], err_msg=name)


def test_resume_after_the_sweep_is_killed_mid_task(cluster, tmp_path):
    path = tmp_path / "kill.yaml"
    data = tiny(name="killed", runs=3, duration=16.0,
                grid={"eps_phi0": [0.04, 0.32, 0.64]})
    path.write_text(json.dumps(data))  # JSON is YAML
    out = tmp_path / "out"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "jelly_sim_node.apps.sweep", str(path), "--out", str(out),
         "--workers", "2", "--no-progress"], env=env, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not list(out.glob("runs/*/run_*.metrics.nc")):
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no task finished within 60 s"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep, its scheduler and its workers
        proc.wait()
        proc.stderr.close()
    sweep = sw.load_sweep(path)
    tasks = sweep.tasks(out)
    done = {(t.point, t.run): os.stat(t.metrics_file).st_mtime_ns for t in tasks
            if sw.task_status(t) == "done"}
    assert 0 < len(done) < len(tasks)
    assert not (out / "results.nc").exists()
    report = sw.run_sweep(sweep, out, scheduler=cluster, progress=False, log=lambda _: None)
    assert report.ok and report.skipped == len(done)
    assert len(report.completed) == len(tasks) - len(done)
    for t in tasks:
        assert sw.task_status(t) == "done"
        if (t.point, t.run) in done:  # finished before the kill: untouched
            assert os.stat(t.metrics_file).st_mtime_ns == done[(t.point, t.run)]
    assert not list(out.glob("runs/*/*.partial"))
    with xr.open_dataset(out / "results.nc") as res:
        assert res["done"].values.all() and np.isfinite(res["R_min_run"].values).all()
    again = sw.run_sweep(sweep, out, scheduler=cluster, progress=False, log=lambda _: None)
    assert again.skipped == len(tasks) and not again.completed


def test_changed_analysis_reuses_the_run_file_and_other_sweeps_are_refused(finished,
                                                                            tmp_path):
    sweep, out, _, _ = finished
    task = next(t for t in sweep.tasks(out) if t.params["behaviour"] == "plain")
    assert sw.task_status(task) == "done"
    windows = sw.parse_sweep(tiny(analysis={"csd_window": [1, 8]}))
    assert all(sw.task_status(t) == "done" for t in windows.tasks(out)
               if t.params["behaviour"] == "plain")  # windows apply when gathering
    changed = sw.parse_sweep(tiny(analysis={"stride": 2}))
    again = next(t for t in changed.tasks(tmp_path) if t.point == task.point)
    os.makedirs(Path(again.run_file).parent)
    os.link(task.run_file, again.run_file)
    assert sw.task_status(again) == "analyse"
    assert sw.run_task(again)["wall_sim_s"] == 0.0
    assert sw.task_status(again) == "done"
    with pytest.raises(sw.SweepError, match="holds the sweep 'tiny'"):
        sw.run_sweep(sw.parse_sweep(tiny(name="other")), out, progress=False)


def test_cli_dry_run_lists_tasks_with_seeds_and_status(finished, cluster, capsys):
    sweep, out, _, _ = finished
    path = out / "again.yaml"
    path.write_text(json.dumps(tiny()))
    assert sw.main([str(path), "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "4 point(s) x 2 run(s)" in text
    assert text.count("[done]") == 4 and text.count("[run]") == 4
    assert str(sweep.seed(0, 0)) in text
    assert sw.main([str(path), "--out", str(out), "--aggregate-only"]) == 0
    # the failed tasks are retried on the next run (and fail again): exit code 1
    assert sw.main([str(path), "--out", str(out), "--scheduler", cluster,
                    "--no-progress"]) == 1
    assert "4 skipped, 4 failed" in capsys.readouterr().out


def test_metrics_files_are_written_without_a_distributed_lock(cluster, tmp_path, monkeypatch):
    """While a distributed client is active, xarray guards each variable it writes with a
    distributed lock (a round trip to the scheduler each, ~1 s per metrics file);
    write_metrics takes a local lock instead."""
    import distributed

    from jelly_analysis_node.analyze import write_metrics

    def refuse(self, *args, **kwargs):
        raise AssertionError("a distributed.Lock was taken")

    monkeypatch.setattr(distributed.Lock, "__init__", refuse)
    metrics = xr.Dataset({"R": ("time", np.arange(5.0)), "hex": ("time", np.ones(5))})
    with distributed.Client(cluster):
        write_metrics(metrics, tmp_path / "m.nc")
    with xr.open_dataset(tmp_path / "m.nc") as back:
        assert back["R"].values.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
