"""Gathering a sweep's finished tasks into ``DIR/results.nc`` (and, on request, each point's
ensemble metrics file).

Output layout::

    DIR/sweep.json                          the resolved sweep and its task table (seeds)
    DIR/runs/p000_<label>/run_00.nc         run file (`jelly-sim run` layout)
    DIR/runs/p000_<label>/run_00.metrics.nc one run's metrics (`jelly-sim analyze` layout,
                                            plus raw cluster-size counts and snapshots)
    DIR/runs/p000_<label>/metrics.nc        the point's M runs as one ensemble (with
                                            --point-metrics)
    DIR/results.nc                          every point, dims (axes..., run, time, ...)
    DIR/failures.json                       tasks that failed, with their parameters

results.nc: one coordinate per axis (numbers, or labels for a variant axis; attributes
``key`` and ``kind``) before the dims of every variable of the `jelly-sim analyze` layout:
``q_run (axes, run, time)``, ``q_smooth (axes, time)``, the extremes ``R_min``, ``tau_R``, ...
``(axes)`` and per run ``R_min_run (axes, run)``, the window means ``*_window`` (and per run
``*_window_run``; ``*_window_<name>`` and ``csd_<name>`` for the named windows), ``csd``,
the time-resolved CSD ``csd_over_time (axes, csd_time, cluster_size)`` (runs averaged, time
bins of about duration / 200) with ``csd_time_samples (axes, csd_time)``, ``density``; swarm
snapshots ``snap_x``, ``snap_y``, ``snap_theta`` (axes, run, snapshot, agent) and
``snap_tracer``, ``snap_u``, ``snap_v`` (axes, run, snapshot, y, x) with ``snapshot_time``
and the labels ``t=300``, ..., ``tau_R``, ``final``; per point ``config`` (JSON) and
``point_label``; per task ``done``, ``task_seed``, ``wall_sim_s``, ``wall_analysis_s``.
A run that did not finish is NaN.

The time windows (CSD, named, extremes) and the smoothing are applied here, from the
per-frame series the tasks saved: change them and ``--aggregate-only``.
"""

from __future__ import annotations

import json
import time as wallclock
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from jelly_analysis_node import timeseries as ts
from jelly_sim_node import __version__
from jelly_sim_node.apps.sweep.plan import Point, Sweep
from jelly_sim_node.apps.sweep.spec import SweepError
from jelly_sim_node.apps.sweep.tasks import Task, read_task_file, task_status
from jelly_sim_node.io.output_files import staged


def aggregate(sweep: Sweep, out: str | Path, log: Callable[[str], None] | None = None,
              point_files: bool = False) -> Path:
    """Gather every finished task into ``DIR/results.nc``.

    Runs are combined per point with :func:`jelly_analysis_node.analyze.combine_runs` from the
    series the tasks saved; missing runs are NaN (``done`` is False). ``point_files`` also
    writes each point's ensemble as ``DIR/runs/<point>/metrics.nc`` (the `jelly-sim analyze`
    layout, for `jelly-sim plot`). Returns the path of results.nc."""
    from jelly_analysis_node import analyze as an  # loads numba: see the package docstring
    from jelly_analysis_node.statistics import default_cluster_radius

    out = Path(out).resolve()
    log = log or (lambda line: None)
    tasks = sweep.tasks(out)
    points = sweep.points()
    by_point: dict[int, list[Task]] = {}
    for t in tasks:
        by_point.setdefault(t.point, []).append(t)
    a = sweep.analysis
    point_sets: dict[int, xr.Dataset] = {}
    done = np.zeros((len(points), sweep.runs), dtype=bool)
    cluster_radius = a.cluster_radius
    for point in points:
        ready = [t for t in by_point[point.index] if task_status(t) == "done"]
        if not ready:
            continue
        loaded = [read_task_file(t.metrics_file) for t in ready]
        runs = [r for r, _, _ in loaded]
        attrs = [x for _, _, x in loaded]
        r_c = cluster_radius if cluster_radius is not None else default_cluster_radius(
            runs[0].tank.size)
        metrics = an.combine_runs(runs, cluster_radius=r_c, csd_window=a.csd_window,
                                  smoothing_window=a.smoothing_window,
                                  density_window=a.density_window,
                                  extremes_window=a.extremes_window)
        metrics = metrics.assign_coords(run=[t.run for t in ready])
        for t in ready:
            done[point.index, t.run] = True
        snap = xr.concat([sn for _, sn, _ in loaded], dim="run", join="outer").assign_coords(
            run=[t.run for t in ready])
        extra = {"wall_sim_s": np.array([float(x["wall_sim_s"]) for x in attrs]),
                 "wall_analysis_s": np.array([float(x["wall_analysis_s"]) for x in attrs])}
        # windowed statistics per run (error bars) and the extra named windows
        new: dict[str, tuple] = {}
        windows = (("csd_window", a.csd_window), *a.windows)
        for wname, window in windows:
            suffix = "" if wname == "csd_window" else f"_{wname}"
            for name in ("mean_cluster_size", "mean_cluster_size_per_agent",
                         "cluster_size_p95"):
                per = np.array([ts.windowed_mean(r.series[name], r.times, window)[0]
                                for r in runs])
                extra[f"{name}_window{suffix}_run"] = per
            if suffix:
                for name in ("mean_cluster_size", "mean_cluster_size_per_agent",
                             "cluster_size_p95"):
                    mean, std = ts.windowed_mean(
                        np.stack([_on_times(r, name, metrics) for r in runs]),
                        metrics["time"].values, window)
                    new[f"{name}_window{suffix}"] = ((), mean)
                    new[f"{name}_window{suffix}_std"] = ((), std)
                width = max(r.size_counts.shape[1] for r in runs)
                counts = np.zeros((len(runs), metrics.sizes["time"], width))
                for k, r in enumerate(runs):
                    place = np.searchsorted(metrics["time"].values, np.round(r.times, 6))
                    counts[k, place, :r.size_counts.shape[1]] = r.size_counts
                csd = ts.windowed_distribution(counts, metrics["time"].values, window)[1:]
                csd = np.concatenate([csd, np.zeros(max(0, metrics.sizes["cluster_size"]
                                                        - csd.size))])
                new[f"csd{suffix}"] = (
                    ("cluster_size",), csd[:metrics.sizes["cluster_size"]],
                    {"units": "1",
                     "long_name": f"rho_c(K) over {window[0]:g}-{window[1]:g} s and the runs"})
        new.update({k: (("run",), v) for k, v in extra.items()})
        metrics = metrics.assign(new)  # one merge: per-variable assignment is slow
        metrics = metrics.merge(snap.drop_vars([c for c in snap.coords if c not in (
            "run", "snapshot")], errors="ignore"), compat="override", join="outer")
        metrics.attrs.update({"point": point.index, "point_label": point.label,
                              "config": sweep.point_config(point).to_json(),
                              "sweep": sweep.name})
        if point_files:
            an.write_metrics(metrics, out / "runs" / point.dirname / "metrics.nc")
        point_sets[point.index] = metrics
    if not point_sets:
        raise SweepError(f"{out}: no finished task to aggregate")
    results = _stack(sweep, points, point_sets, done)
    path = out / "results.nc"
    with staged({"results": path}) as part:
        an.write_metrics(results, part["results"])
    log(f"wrote {path}: {int(done.sum())}/{done.size} runs over {len(points)} point(s)")
    return path


def _on_times(run, name: str, metrics) -> np.ndarray:
    out = np.full(metrics.sizes["time"], np.nan)
    place = np.searchsorted(metrics["time"].values, np.round(run.times, 6))
    out[place] = run.series[name]
    return out


def _stack(sweep: Sweep, points: list[Point], point_sets: dict, done: np.ndarray):
    """Point datasets -> one dataset with the axes as leading dims (missing = NaN)."""
    shape = sweep.shape
    runs = np.arange(sweep.runs)
    sizes: dict[str, int] = {"run": sweep.runs}
    template: dict[str, tuple[tuple[str, ...], Any, dict]] = {}
    coord_sets: dict[str, Any] = {}
    for ds in point_sets.values():
        for dim, n in ds.sizes.items():
            if dim != "run":
                sizes[dim] = max(sizes.get(dim, 0), n)
        for name, var in ds.data_vars.items():
            template.setdefault(name, (var.dims, var.dtype, dict(var.attrs)))
        for c in ("time", "cluster_size", "x_centre", "y_centre", "snapshot", "csd_time"):
            if c in ds.coords and (c not in coord_sets or ds[c].size > coord_sets[c].size):
                coord_sets[c] = ds[c]
    axis_dims = tuple(a.name for a in sweep.axes)
    data = {}
    for name, (dims, dtype, attrs) in template.items():
        full_shape = shape + tuple(sizes[d] for d in dims)
        pad = 0.0 if name.startswith("csd") and "cluster_size" in dims else np.nan
        if dtype.kind in "OUS":
            arr = np.full(full_shape, "", dtype=object)
        else:
            arr = np.full(full_shape, np.nan, dtype=dtype if dtype.kind == "f" else np.float64)
        for point in points:
            ds = point_sets.get(point.index)
            if ds is None or name not in ds:
                continue
            var = ds[name]
            if "run" in dims:
                var = var.reindex(run=runs)
            target = np.unravel_index(point.index, shape) if shape else ()
            if dtype.kind not in "OUS":
                arr[target] = pad
            index = tuple(slice(0, var.sizes[d]) for d in dims)
            arr[target + index] = var.values
        data[name] = (axis_dims + dims, arr, attrs)
    configs = np.empty(shape, dtype=object)
    labels = np.empty(shape, dtype=object)
    for point in points:
        target = np.unravel_index(point.index, shape) if shape else ()
        configs[target] = sweep.point_config(point).to_json()
        labels[target] = point.label
    data["config"] = (axis_dims, configs, {"long_name": "resolved config of the point (JSON)"})
    data["point_label"] = (axis_dims, labels, {"long_name": "point label"})
    data["done"] = (axis_dims + ("run",), done.reshape(shape + (sweep.runs,)).astype(np.int8),
                    {"long_name": "1 if the run finished and is included"})
    seeds = np.array([[sweep.seed(p.index, r) for r in runs] for p in points], dtype=np.int64)
    data["task_seed"] = (axis_dims + ("run",), seeds.reshape(shape + (sweep.runs,)),
                         {"long_name": "seed of each (point, run)"})
    coords: dict[str, Any] = {"run": ("run", runs.astype(np.int32))}
    for axis in sweep.axes:
        values = np.array(axis.values, dtype=object if axis.is_variant else None)
        if values.dtype.kind in "OU":
            values = values.astype(object)
        coords[axis.name] = (axis.name, values, {
            "key": axis.key or "", "kind": "variant" if axis.is_variant else "config",
            "overrides": json.dumps(list(axis.overrides))})
    for name, c in coord_sets.items():
        values = c.values
        if name in ("time", "cluster_size", "snapshot", "csd_time") and values.size < sizes.get(
                c.dims[0], values.size):
            continue
        coords[name] = (c.dims[0], values, dict(c.attrs))
    if "cluster_size" in sizes and "cluster_size" not in coords:
        coords["cluster_size"] = ("cluster_size", np.arange(1, sizes["cluster_size"] + 1,
                                                            dtype=np.int32))
    first = next(iter(point_sets.values()))
    attrs = {k: v for k, v in first.attrs.items() if k not in (
        "point", "point_label", "config", "history")}
    attrs.update({
        "title": f"jelly-twin sweep {sweep.name}{' (quick)' if sweep.quick else ''}",
        "sweep": sweep.name, "sweep_description": sweep.description,
        "paper": sweep.paper, "quick": int(sweep.quick), "axes": json.dumps(list(axis_dims)),
        "sweep_json": json.dumps(sweep.to_dict()), "runs_per_point": sweep.runs,
        "duration": sweep.duration, "base_config": sweep.base.to_json(),
        "code_version": __version__,
        "created": wallclock.strftime("%Y-%m-%d %H:%M:%S"),
    })
    return xr.Dataset(data, coords, attrs)
