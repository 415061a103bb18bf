"""A simulated run against an observed one, after the fact: the live comparison of
:mod:`.comparison` (its windows and distances) replayed over two run datasets, the library
behind ``jelly-sim compare``.

:func:`compare_runs` walks the frames of both runs in time order (the observed clock shifted
so that both start together) through one :class:`~.comparison.MetricsWindow` per stream,
as the analysis node does with its two topics, and records :func:`~.comparison.compare` at
every frame of the overlap once both streams have one. Over the whole overlap it also
compares the cluster-size distributions and density maps (the same distances, over every
frame). :func:`overlay_dataset` turns the result into the dataset that
``figures.fit_quality.fit_quality_figure`` draws (observed against the simulation).

Comparison file layout (dim ``time``, the union of the frame times in the overlap, on the
simulation's clock; ``cluster_size``; ``y_centre``, ``x_centre``): every
:data:`~.comparison.COMPARISON_SERIES` ``q(time)``; the compared measures of each stream
``R_sim``, ``R_observed``, ``hex_...``, ``mean_cluster_size_...`` (time); over the overlap
``csd_sim``, ``csd_observed`` (cluster_size) and ``density_sim``, ``density_observed``; the
attributes ``<q>_mean`` (mean over the frames; the absolute value for the differences),
``csd_distance_overlap``, ``csd_wasserstein_overlap``, ``density_distance_overlap``,
``observed_time_shift`` [s], ``overlap`` [s], and the settings (R_c, n, m, window).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from jelly_analysis_node.comparison import (
    COMPARISON_SERIES,
    DEFAULT_WINDOW,
    MetricsWindow,
    compare,
    hellinger_distance,
    ks_distance,
    wasserstein_distance,
)
from jelly_analysis_node.run_files import RunFileError, run_tank, run_times, run_variable
from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry

#: The per-frame measures compared, with the difference that compares them.
MEASURES = {"R": "R_difference", "hex": "hex_difference",
            "mean_cluster_size": "mean_cluster_size_difference"}
DIFFERENCES = tuple(MEASURES.values())
_LONG_NAMES = {"R": ("m", "R_n, mean distance to the n nearest neighbours"),
               "hex": ("1", "Hex_m, hexagonal order of the m nearest neighbours"),
               "mean_cluster_size": ("1", "<K>, mean cluster size (per cluster)")}


def _frames(ds: xr.Dataset, source: str, stats: SwarmStatistics, shift: float, end: float):
    times = run_times(ds, source) + shift
    keep = np.flatnonzero(times <= end + 1e-9)
    x = run_variable(ds, "x", source).values[keep]
    y = run_variable(ds, "y", source).values[keep]
    return [(float(times[k]), stats.compute(np.column_stack((x[i], y[i]))))
            for i, k in enumerate(keep)]


def same_tank(sim: xr.Dataset, observed: xr.Dataset, sim_source: str = "sim",
              observed_source: str = "observed") -> tuple[float, np.ndarray]:
    """The simulation's tank (``run_files.run_tank``: size, wall mask), in which both runs
    are measured (so the observed run's own grid does not matter); RunFileError if the
    observed tank has another size."""
    size, solid = run_tank(sim, sim_source, need_solid=False)
    obs_size, _ = run_tank(observed, observed_source, need_solid=False)
    if not np.isclose(size, obs_size, rtol=1e-6):
        raise RunFileError(f"{observed_source}: the tank's {obs_size:g} m differ from "
                           f"{sim_source}'s {size:g} m: simulate the observed tank (--set "
                           f"tank.size=...) or import it with --tank-size")
    return size, solid


def compare_runs(sim: xr.Dataset, observed: xr.Dataset, *, cluster_radius: float,
                 n_nearest: int, m_nearest: int, window: float = DEFAULT_WINDOW,
                 sim_source: str = "sim", observed_source: str = "observed") -> xr.Dataset:
    """The comparison dataset (module docstring) of two run datasets of one tank.

    Both are measured in the simulation's tank and grid (:func:`same_tank`).
    Raises RunFileError if the tank sizes differ or the runs do not overlap."""
    size, solid = same_tank(sim, observed, sim_source, observed_source)
    sim_times, obs_times = run_times(sim, sim_source), run_times(observed, observed_source)
    shift = float(sim_times[0] - obs_times[0])
    end = min(sim_times[-1], obs_times[-1] + shift)
    if end < sim_times[0]:
        raise RunFileError(f"{sim_source} and {observed_source} share no time span")
    stats = SwarmStatistics(TankGeometry(size, solid), n_nearest=n_nearest,
                            m_nearest=m_nearest, cluster_radius=cluster_radius, voronoi=False)
    events = sorted([(t, 0, m) for t, m in _frames(sim, sim_source, stats, 0.0, end)]
                    + [(t, 1, m) for t, m in _frames(observed, observed_source, stats,
                                                     shift, end)], key=lambda e: e[:2])
    streams = (MetricsWindow(window), MetricsWindow(window))
    overlap = (MetricsWindow(end - sim_times[0] + 1.0), MetricsWindow(end - sim_times[0] + 1.0))
    rows: list[dict[str, float]] = []
    times: list[float] = []
    for t, which, metrics in events:
        streams[which].add(t, metrics)
        overlap[which].add(t, metrics)
        if streams[0].latest is None or streams[1].latest is None:
            continue
        row = compare(*streams)
        for name in MEASURES:
            row[f"{name}_sim"] = float(getattr(streams[0].latest, name))
            row[f"{name}_observed"] = float(getattr(streams[1].latest, name))
        if times and np.isclose(times[-1], t):
            rows[-1] = row  # two frames at one stamp: one row, after both
        else:
            rows.append(row)
            times.append(t)
    data = {}
    for name, (unit, long_name) in COMPARISON_SERIES.items():
        data[name] = ("time", np.array([r[name] for r in rows]), {"units": unit,
                                                                  "long_name": long_name})
    for name, (unit, long_name) in _LONG_NAMES.items():
        for stream in ("sim", "observed"):
            data[f"{name}_{stream}"] = ("time", np.array([r[f"{name}_{stream}"] for r in rows]),
                                        {"units": unit, "long_name": f"{long_name}, {stream}"})
    rho = [w.distribution()[1:] for w in overlap]
    width = max(r.size for r in rho)
    for stream, r in zip(("sim", "observed"), rho, strict=True):
        data[f"csd_{stream}"] = ("cluster_size", np.pad(r, (0, width - r.size)),
                                 {"units": "1", "long_name": f"rho_c(K) over the overlap, "
                                                             f"{stream}"})
    maps = [w.density() for w in overlap]
    for stream, m in zip(("sim", "observed"), maps, strict=True):
        data[f"density_{stream}"] = (("y_centre", "x_centre"),
                                     m if m is not None else np.full(solid.shape, np.nan),
                                     {"units": "m-2", "long_name": f"agent density over the "
                                                                   f"overlap, {stream}"})
    centres = (np.arange(solid.shape[0]) + 0.5) * size / solid.shape[0]
    coords = {"time": ("time", np.array(times), {"units": "s", "long_name": "time, on the "
                                                  "simulation's clock"}),
              "cluster_size": ("cluster_size", np.arange(1, width + 1, dtype=np.int32),
                               {"units": "1", "long_name": "K: agents in a cluster"}),
              "x_centre": ("x_centre", centres, {"units": "m", "axis": "X"}),
              "y_centre": ("y_centre", centres, {"units": "m", "axis": "Y"})}
    attrs = {"title": "jelly-twin comparison of a simulation with an observation",
             "sim": sim_source, "observed": observed_source, "observed_time_shift": shift,
             "overlap": end - sim_times[0], "cluster_radius": cluster_radius,
             "n_nearest": n_nearest, "m_nearest": m_nearest, "window": window,
             "tank_size": size,
             "csd_distance_overlap": ks_distance(*rho),
             "csd_wasserstein_overlap": wasserstein_distance(*rho),
             "density_distance_overlap": hellinger_distance(*maps)}
    for name in COMPARISON_SERIES:
        values = np.array([r[name] for r in rows])
        values = np.abs(values) if name in DIFFERENCES else values
        attrs[f"{name}_mean"] = float(np.nanmean(values)) if np.isfinite(values).any() \
            else np.nan
    return xr.Dataset(data, coords, attrs)


def summary_lines(result: xr.Dataset) -> list[str]:
    """The distances of a comparison dataset, for the terminal."""
    a = result.attrs
    head = (f"{a['sim']} vs {a['observed']}: {result.sizes['time']} frames over "
            f"{a['overlap']:.3g} s (observed shifted by {a['observed_time_shift']:+.3g} s), "
            f"R_c = {a['cluster_radius']:.3g} m, n = {a['n_nearest']}, m = {a['m_nearest']}")
    lines = [head]
    for name, (unit, long_name) in COMPARISON_SERIES.items():
        if name.startswith("window_frames") or name == "time_offset":
            continue
        mean = "mean |.|" if name in DIFFERENCES else "mean"
        lines.append(f"  {name:>32} {mean:>8} = {a[f'{name}_mean']:.4g} {unit:<3} {long_name}")
    for name in ("csd_distance", "csd_wasserstein", "density_distance"):
        lines.append(f"  {name + ' (whole overlap)':>41} = {a[f'{name}_overlap']:.4g}")
    return lines


def overlay_dataset(result: xr.Dataset) -> xr.Dataset:
    """The comparison as ``figures.fit_quality``'s dataset: one panel per measure (R, Hex,
    <K> over time, the CSD as a cumulative fraction over K, the density map), the observed
    curve against the simulation (config "simulation"), the distance in the panel's title."""
    names = [*MEASURES, "csd", "density"]
    ds = xr.Dataset(coords={"config": ["simulation"], "run": [0], "statistic": names})
    time = result["time"]
    for name in MEASURES:
        unit, long_name = _LONG_NAMES[name]
        attrs = {"long_name": long_name, "units": unit, "kind": "series"}
        ds.coords[f"{name}_x"] = (f"{name}_x", time.values, {"long_name": "time", "units": "s"})
        ds[f"{name}_observed"] = (f"{name}_x", result[f"{name}_observed"].values, attrs)
        ds[f"{name}_twin"] = (("config", "run", f"{name}_x"),
                              result[f"{name}_sim"].values[None, None], attrs)
    attrs = {"long_name": "cumulative cluster-size distribution", "units": "1",
             "kind": "series"}
    ds.coords["csd_x"] = ("csd_x", result["cluster_size"].values.astype(float),
                          {"long_name": "cluster size K", "units": "agents"})
    ds["csd_observed"] = ("csd_x", _cumulative(result["csd_observed"].values), attrs)
    ds["csd_twin"] = (("config", "run", "csd_x"),
                      _cumulative(result["csd_sim"].values)[None, None], attrs)
    attrs = {"long_name": "density", "units": "m-2", "kind": "map"}
    ds.coords["density_x"] = ("density_x", result["x_centre"].values, {"units": "m"})
    ds.coords["density_y"] = ("density_y", result["y_centre"].values, {"units": "m"})
    ds["density_observed"] = (("density_y", "density_x"), result["density_observed"].values,
                              attrs)
    ds["density_twin"] = (("config", "run", "density_y", "density_x"),
                          result["density_sim"].values[None, None], attrs)
    a = result.attrs
    distances = [a["R_difference_mean"], a["hex_difference_mean"],
                 a["mean_cluster_size_difference_mean"], a["csd_distance_overlap"],
                 a["density_distance_overlap"]]
    ds["distance_mean"] = (("config", "statistic"), np.array([distances]),
                           {"long_name": "mean |difference| (R, Hex, <K>), KS (CSD), "
                                         "Hellinger (density)"})
    ds["targeted"] = ("statistic", np.zeros(len(names), dtype=np.int8))
    return ds


def _cumulative(rho: np.ndarray) -> np.ndarray:
    total = np.nansum(rho)
    return np.cumsum(rho) / total if total > 0 else np.full(rho.shape, np.nan)
