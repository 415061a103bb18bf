"""One task of a sweep, a (point, run): its seed, its status on disk, running it on a worker,
and reading back the metrics file it wrote.

A task simulates its run to a run file (the `jelly-sim run` layout), analyses it
(:mod:`jelly_analysis_node.analyze`) and writes its metrics file (the `jelly-sim analyze`
layout plus the raw cluster-size counts and the swarm snapshots), each under a temporary name
renamed when complete, so a killed task leaves nothing that looks done.

Resume: a task whose metrics file matches its config, seed, snapshots and per-frame analysis
settings (:data:`FRAME_ANALYSIS_KEYS`; with ``snapshot_at_tau`` also
:data:`TAU_ANALYSIS_KEYS`) is done; a run file that matches its config and seed is analysed
again rather than re-run. The time windows are applied when the results are gathered, so
changing them needs no task re-run.
"""

from __future__ import annotations

import json
import math
import os
import time as wallclock
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jelly_sim_node import __version__, params
from jelly_sim_node.dask_cluster import set_worker_env
from jelly_sim_node.io.output_files import staged

SEED_BITS = 63
#: The analysis settings that shape a task's per-frame series; the snapshot at tau*_R also
#: depends on the smoothing and the extremes window, so with ``snapshot_at_tau`` these count.
FRAME_ANALYSIS_KEYS = ("cluster_radius", "density_window", "stride", "voronoi")
TAU_ANALYSIS_KEYS = ("smoothing_window", "extremes_window")


def format_value(value: Any) -> str:
    """A value as it appears in labels and reports: floats in %g, the rest as str."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def task_seed(entropy: int, point: int, run: int) -> int:
    """Seed of task (point, run) of the sweep identified by ``entropy``: SeedSequence's first
    word, cut to 63 bits. A pure function of the sweep and the task, never of scheduling."""
    seq = np.random.SeedSequence(entropy=entropy, spawn_key=(int(point), int(run)))
    return int(seq.generate_state(1, np.uint64)[0] >> np.uint64(64 - SEED_BITS))


@dataclass(frozen=True, repr=False)
class Task:
    """One (point, run): everything a worker needs, as plain data."""

    sweep: str
    point: int
    run: int
    seed: int
    label: str
    params: dict[str, Any]  # axis name -> value, for reports
    config: str  # the full resolved config as JSON (seed and duration applied)
    run_file: str
    metrics_file: str
    analysis: dict[str, Any]  # Analysis.to_dict() of the sweep
    snapshots: tuple[float, ...]
    snapshot_at_tau: bool
    run_files: str  # keep | drop

    def describe(self) -> str:
        return f"point {self.point} ({self.label}) run {self.run} (seed {self.seed})"

    def __repr__(self) -> str:  # short: dask logs failed tasks with their arguments
        return f"Task({self.sweep}: {self.describe()})"


def _frame_analysis(analysis: dict[str, Any], at_tau: bool) -> str:
    keys = FRAME_ANALYSIS_KEYS + (TAU_ANALYSIS_KEYS if at_tau else ())
    return json.dumps({k: analysis[k] for k in keys}, sort_keys=True)


def task_status(task: Task) -> str:
    """'done' (metrics file matches), 'analyse' (run file matches) or 'run'."""
    import netCDF4

    def attrs(path: str) -> dict[str, Any] | None:
        if not os.path.exists(path):
            return None
        try:
            with netCDF4.Dataset(path) as ds:
                return {k: ds.getncattr(k) for k in ds.ncattrs()}
        except OSError:
            return None

    m = attrs(task.metrics_file)
    if m is not None and m.get("task_config") == task.config and int(
            m.get("task_seed", -1)) == task.seed and m.get("task_snapshots") == json.dumps(
            [list(task.snapshots), task.snapshot_at_tau]):
        try:
            same = _frame_analysis(json.loads(m["task_analysis"]), task.snapshot_at_tau) \
                == _frame_analysis(task.analysis, task.snapshot_at_tau)
        except (KeyError, ValueError):
            same = False
        if same:
            return "done"  # whether or not the run file was kept
    r = attrs(task.run_file)
    if r is not None and r.get("config") == task.config and int(r.get("seed", -1)) == task.seed:
        return "analyse"
    return "run"


def run_task(task: Task) -> dict[str, Any]:
    """Simulate (unless a matching run file exists), analyse and write the task's files.

    Returns a small summary (timings and the run's extremes). Runs on a dask worker; all it
    needs is in ``task``."""
    set_worker_env()  # before numba loads (the simulation and the analysis import it)
    from jelly_analysis_node import analyze as an
    from jelly_analysis_node.run_files import open_run, run_tank
    from jelly_analysis_node.statistics import default_cluster_radius
    from jelly_sim_node.apps.run import run_to_file

    run_path, metrics_path = Path(task.run_file), Path(task.metrics_file)
    run_path.parent.mkdir(parents=True, exist_ok=True)
    status = task_status(task)
    if status == "done":
        return {"point": task.point, "run": task.run, "status": "skipped"}
    started = wallclock.perf_counter()
    sim_wall = 0.0
    if status == "run":
        cfg = params.from_dict(json.loads(task.config))
        with staged({"run": run_path}) as part:
            run_to_file(cfg, part["run"], progress=False,
                        command=f"jelly-sim sweep {task.sweep}: {task.describe()}")
        sim_wall = wallclock.perf_counter() - started
    analysed = wallclock.perf_counter()
    a = task.analysis
    with open_run(run_path) as ds:
        cluster_radius = a["cluster_radius"]
        if cluster_radius is None:
            tank_size, _ = run_tank(ds, str(run_path))
            cluster_radius = default_cluster_radius(tank_size)
        view = ds.isel(time=slice(None, None, a["stride"])) if a["stride"] > 1 else ds
        density_window = tuple(a["density_window"]) if a["density_window"] else None
        series = an.analyze_run(view, source=str(run_path), cluster_radius=cluster_radius,
                                voronoi=a["voronoi"], density_window=density_window)
        extremes_window = tuple(a["extremes_window"]) if a.get("extremes_window") else None
        metrics = an.combine_runs([series], cluster_radius=cluster_radius,
                                  csd_window=tuple(a["csd_window"]),
                                  smoothing_window=a["smoothing_window"],
                                  density_window=density_window,
                                  extremes_window=extremes_window)
        times = list(task.snapshots)
        labels = [f"t={format_value(t)}" for t in times]
        if task.snapshot_at_tau:
            tau = float(metrics["tau_R"])
            times.append(tau if math.isfinite(tau) else float(series.times[-1]))
            labels.append("tau_R")
        times.append(float(series.times[-1]))
        labels.append("final")
        snaps = _snapshots(ds, times, labels)
    analysis_wall = wallclock.perf_counter() - analysed
    metrics = metrics.assign(_raw_series(series)).merge(snaps)
    metrics.attrs.update({
        "task_sweep": task.sweep, "task_point": task.point, "task_run": task.run,
        "task_seed": task.seed, "task_label": task.label,
        "task_params": json.dumps(task.params), "task_config": task.config,
        "task_analysis": json.dumps(task.analysis, sort_keys=True),
        "task_snapshots": json.dumps([list(task.snapshots), task.snapshot_at_tau]),
        "density_frames": series.density_frames, "wall_sim_s": sim_wall,
        "wall_analysis_s": analysis_wall, "code_version": __version__,
    })
    with staged({"metrics": metrics_path}) as part:
        an.write_metrics(metrics, part["metrics"])
    if task.run_files == "drop":
        run_path.unlink(missing_ok=True)
    return {"point": task.point, "run": task.run, "status": status, "seed": task.seed,
            "wall_sim_s": sim_wall, "wall_analysis_s": analysis_wall,
            "wall_s": wallclock.perf_counter() - started,
            "R_min": float(metrics["R_min"]), "tau_R": float(metrics["tau_R"])}


def _raw_series(series) -> dict[str, Any]:
    """What combine_runs needs beyond the metrics file to rebuild the RunSeries exactly."""
    return {"size_counts": (("time", "size_k"), series.size_counts.astype(np.int32),
                            {"units": "1", "long_name": "clusters of size K (index K) per "
                                                        "frame"})}


def _snapshots(ds, times: Sequence[float], labels: Sequence[str]):
    """The frames nearest to ``times`` of the run ``ds``: agents and fields, labelled."""
    import xarray as xr

    t = np.asarray(ds["time"].values, dtype=np.float64)
    idx = [int(np.argmin(np.abs(t - target))) for target in times]
    data = {"snapshot_time": (("snapshot",), t[idx], {"units": "s"})}
    for name in ("x", "y", "theta"):
        if name in ds.variables:
            data[f"snap_{name}"] = (("snapshot", "agent"),
                                    np.asarray(ds[name].isel(time=idx).values, np.float64),
                                    {"units": ds[name].attrs.get("units", "")})
    for name in ("tracer", "u", "v"):
        if name in ds.variables:
            data[f"snap_{name}"] = (("snapshot", "y", "x"),
                                    np.asarray(ds[name].isel(time=idx).values, np.float32),
                                    {"units": ds[name].attrs.get("units", "")})
    return xr.Dataset(data, coords={"snapshot": ("snapshot", np.array(labels, dtype=object))})


def read_task_file(metrics_path: str | Path) -> tuple[Any, Any, dict[str, Any]]:
    """A task's metrics file -> (RunSeries, snapshots Dataset, attributes).

    The :class:`~jelly_analysis_node.analyze.RunSeries` is rebuilt exactly as the task
    analysed it (per-frame series, raw cluster-size counts, density, tank), so runs combine
    as if analysed together. Read with netCDF4 directly (xarray's decoding of ~100 variables
    costs more than the data)."""
    import netCDF4
    import xarray as xr

    from jelly_analysis_node.analyze import RunSeries
    from jelly_analysis_node.statistics import SERIES, TankGeometry

    with netCDF4.Dataset(metrics_path) as nc:
        nc.set_auto_mask(False)
        attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}

        def get(name):
            return np.asarray(nc[name][...])

        frames = nc.dimensions["time"].size
        series = {name: (get(f"{name}_run")[0].astype(np.float64) if f"{name}_run" in
                         nc.variables else np.full(frames, np.nan)) for name in SERIES}
        tank = TankGeometry(float(attrs["tank_size"]), get("solid").astype(bool))
        run = RunSeries(source=str(get("run_file")[0]), times=get("time").astype(np.float64),
                        series=series, size_counts=get("size_counts").astype(np.int32),
                        density=get("density_run")[0].astype(np.float64),
                        density_frames=int(attrs.get("density_frames", 0)), tank=tank,
                        seed=int(get("seed")[0]), code_version=str(attrs.get("code_versions", "")))
        snaps = {}
        for name, var in nc.variables.items():
            if name.startswith("snap") and name != "snapshot":
                snaps[name] = (var.dimensions, get(name), {"units": getattr(var, "units", "")})
        labels = np.array([str(v) for v in get("snapshot")], dtype=object)
    return run, xr.Dataset(snaps, coords={"snapshot": ("snapshot", labels)}), attrs
