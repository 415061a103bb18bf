"""Run files in, the paper's statistics out: the library behind ``jelly-sim analyze`` (its
command line is ``jelly_sim_node.apps.analysis_commands``).

:func:`analyze_runs` reads run files (the layout written by ``jelly-sim run``, in
``jelly_sim_node.io.run_file``), computes every per-frame measure of :mod:`.statistics` and the
over-time and over-run statistics of :mod:`.timeseries`; :func:`write_metrics` writes them as
one NetCDF file (``jelly_analysis_node.figures.metrics`` draws it).

METRICS.nc layout (dims ``run``, ``time``, ``cluster_size``, ``y``, ``x``), for every series
``q`` of ``R, R_voronoi, hex, hex_voronoi, tracer_ratio, phi_agents, phi_tank,
mean_cluster_size, mean_cluster_size_per_agent, cluster_size_p95`` (and the counts
``n_agents, n_missing, n_clusters``):

- ``q(time)``: ensemble mean over the runs of the raw per-frame values (units as attribute);
- ``q_std(time)``: spread, the sample standard deviation between runs;
- ``q_run(run, time)``: each run;
- ``q_smooth(time)``, ``q_smooth_std(time)``: the plotted series, Gaussian-smoothed (20 s)
  ensemble mean and the spread of the smoothed runs. For R and Hex (and their Voronoi
  variants) this is the series normalised by its value near t = 0 (attribute ``normalised``),
  also kept unsmoothed as ``q_normalised(time)`` with the references ``q_initial(run)``.

Extremes, from the smoothed ensemble-mean (normalised) series (searched over all frames or
``--extremes-window``): ``R_min, tau_R, hex_max,
tau_hex, R_voronoi_max, tau_R_voronoi, hex_voronoi_max, tau_hex_voronoi, tracer_ratio_max,
tau_tracer_ratio`` (and ``..._run(run)`` from each smoothed run); ``R_min_absolute`` [m].
Cluster-size distribution: ``csd(cluster_size)`` averaged over the window and the runs,
``csd_run(run, cluster_size)``; over time ``csd_over_time(csd_time, cluster_size)`` (paper
Fig. 4b), the same per-cluster fractions averaged over the frames of time bins of about
duration / 200 (a whole number of frames, width in the ``csd_time`` attribute ``bin_width``)
and the runs, with the sample counts ``csd_time_samples(csd_time)`` (the ``csd`` of a window
the bins tile is their sample-weighted mean); windowed means
``mean_cluster_size_window`` etc. Density: ``density(y, x)`` [1/m^2], time-averaged and
ensemble-averaged, ``density_run(run, y, x)``, with ``solid(y, x)``.
"""

from __future__ import annotations

import contextlib
import time as wallclock
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from jelly_analysis_node import timeseries as ts
from jelly_analysis_node.analysis_defaults import AnalysisSettings, DataShape
from jelly_analysis_node.run_files import (
    RunFileError,
    incomplete_note,
    open_run,
    run_tank,
    run_times,
    run_variable,
)
from jelly_analysis_node.statistics import (
    M_NEAREST,
    N_NEAREST,
    SERIES,
    SwarmStatistics,
    TankGeometry,
    default_cluster_radius,
)

#: The series the paper plots; the first four are normalised by their value near t = 0.
PAPER_SERIES = ("R", "R_voronoi", "hex", "hex_voronoi", "tracer_ratio", "phi_agents",
                "phi_tank", "mean_cluster_size", "mean_cluster_size_per_agent",
                "cluster_size_p95")
NORMALISED = ("R", "R_voronoi", "hex", "hex_voronoi")
COUNTS = ("n_agents", "n_missing", "n_clusters")
TRACER_SERIES = ("tracer_ratio", "phi_agents", "phi_tank")

#: Extremes read off the smoothed ensemble mean: series -> (kind, value name, time name, label)
EXTREMES = {
    "R": ("min", "R_min", "tau_R", "R_min"),
    "hex": ("max", "hex_max", "tau_hex", "Hex_max"),
    "R_voronoi": ("max", "R_voronoi_max", "tau_R_voronoi", "R_max (Voronoi)"),
    "hex_voronoi": ("max", "hex_voronoi_max", "tau_hex_voronoi", "Hex_max (Voronoi)"),
    "tracer_ratio": ("max", "tracer_ratio_max", "tau_tracer_ratio", "Phi_max"),
}
WINDOWED = ("mean_cluster_size", "mean_cluster_size_per_agent", "cluster_size_p95")

FRAME_CHUNK = 256  # frames read from a run file at a time




# -- one run -------------------------------------------------------------------------------------

@dataclass
class RunSeries:
    """The per-frame measures of one run.

    ``series`` maps every name of :data:`.statistics.SERIES` to (T,) values; ``size_counts``
    (T, K_max + 1) the clusters of each size K per frame; ``density`` (ny, nx) [1/m^2] the
    mean over the frames in the density window (``density_frames`` of them)."""

    source: str
    times: np.ndarray
    series: dict[str, np.ndarray]
    size_counts: np.ndarray
    density: np.ndarray
    density_frames: int
    tank: TankGeometry
    seed: int
    code_version: str


def analyze_run(ds: xr.Dataset, *, source: str = "run", n_nearest: int = N_NEAREST,
                m_nearest: int = M_NEAREST, cluster_radius: float | None = None,
                voronoi: bool = True, positions_only: bool = False,
                density_window: tuple[float, float] | None = None) -> RunSeries:
    """Every per-frame measure of one run dataset (the run-file layout).

    Args:
        ds: the run (from :func:`open_run`); read frame chunk by frame chunk.
        cluster_radius: R_c [m]; default :func:`.statistics.default_cluster_radius` of the
            tank size.
        positions_only: no tracer measures; 'tracer' and 'solid' need not be present.
        density_window: (t0, t1) [s] of the time-averaged density map; default all frames.
    Raises:
        RunFileError: a variable is missing or malformed (the message names it).
    """
    hint = " (pass --positions-only to analyse positions alone)"
    times = run_times(ds, source)
    x = run_variable(ds, "x", source)
    y = run_variable(ds, "y", source)
    tracer = None if positions_only else run_variable(ds, "tracer", source, hint)
    try:
        tank = TankGeometry(*run_tank(ds, source, need_solid=not positions_only))
    except ValueError as err:  # no fluid cell, a size that is not positive
        raise RunFileError(f"{source}: {err}") from err
    if tracer is not None and tracer.shape[1:] != tank.solid.shape:
        raise RunFileError(f"{source}: 'tracer' grid {tracer.shape[1:]} != 'solid' "
                           f"{tank.solid.shape}")
    r_c = default_cluster_radius(tank.size) if cluster_radius is None else cluster_radius
    stats = SwarmStatistics(tank, n_nearest=n_nearest, m_nearest=m_nearest,
                            cluster_radius=r_c, voronoi=voronoi)
    n_frames = times.size
    series = {name: np.full(n_frames, np.nan) for name in SERIES}
    counts: list[np.ndarray] = []
    density_sum = np.zeros(tank.solid.shape)
    in_density = ts.in_window(times, density_window)
    for start in range(0, n_frames, FRAME_CHUNK):
        stop = min(start + FRAME_CHUNK, n_frames)
        xs = np.asarray(x[start:stop].values, dtype=np.float64)
        ys = np.asarray(y[start:stop].values, dtype=np.float64)
        phi = None if tracer is None else np.asarray(tracer[start:stop].values, np.float64)
        for k in range(stop - start):
            frame = stats.compute(np.column_stack((xs[k], ys[k])),
                                  None if phi is None else phi[k])
            for name, value in frame.scalars().items():
                series[name][start + k] = value
            counts.append(frame.cluster_size_counts)
            if in_density[start + k]:
                density_sum += frame.density
    width = max((c.size for c in counts), default=1)
    size_counts = np.zeros((n_frames, width), dtype=np.int32)
    for k, c in enumerate(counts):
        size_counts[k, :c.size] = c
    n_density = int(in_density.sum())
    density = density_sum / n_density if n_density else np.full(tank.solid.shape, np.nan)
    return RunSeries(source, times, series, size_counts, density, n_density, tank,
                     int(ds.attrs.get("seed", -1)), str(ds.attrs.get("code_version", "")))


# -- many runs -------------------------------------------------------------------------------------

def _common_times(runs: Sequence[RunSeries]) -> tuple[np.ndarray, list[np.ndarray]]:
    """The union of the runs' frame times (to the microsecond) and each run's places in it."""
    rounded = [np.round(r.times, 6) for r in runs]
    union = np.unique(np.concatenate(rounded))
    return union, [np.searchsorted(union, t) for t in rounded]


def _on_common(values: np.ndarray, place: np.ndarray, size: int) -> np.ndarray:
    out = np.full(size, np.nan)
    out[place] = values
    return out


def combine_runs(runs: Sequence[RunSeries], *, cluster_radius: float,
                 n_nearest: int = N_NEAREST, m_nearest: int = M_NEAREST,
                 csd_window: tuple[float, float] = ts.CSD_WINDOW,
                 smoothing_window: float = ts.SMOOTHING_WINDOW,
                 normalisation_span: float = ts.NORMALISATION_SPAN,
                 density_window: tuple[float, float] | None = None,
                 extremes_window: tuple[float, float] | None = None) -> xr.Dataset:
    """The metrics dataset (layout in the module docstring) from the analysed runs.

    ``extremes_window`` (t0, t1) [s] limits the search for R_min, Hex_max, Phi_max and their
    tau* (default the whole run)."""
    if not runs:
        raise ValueError("no runs to combine")
    tank = runs[0].tank
    for r in runs[1:]:
        if r.tank.size != tank.size or r.tank.solid.shape != tank.solid.shape:
            raise RunFileError(f"{r.source}: tank {r.tank.size} m / {r.tank.cells} cells "
                               f"differs from {runs[0].source} ({tank.size} m / "
                               f"{tank.cells} cells); runs of one ensemble share a tank")
    times, places = _common_times(runs)
    n_t = times.size
    data: dict[str, tuple] = {}

    def put(name, dims, values, units, long_name, **attrs):
        data[name] = (dims, values, {"units": units, "long_name": long_name, **attrs})

    for name in (*PAPER_SERIES, *COUNTS):
        units, long_name = SERIES[name]
        per_run = np.stack([_on_common(r.series[name], p, n_t) for r, p in zip(runs, places)])
        mean, spread, _ = ts.ensemble(per_run)
        put(f"{name}_run", ("run", "time"), per_run, units, f"{long_name}, each run")
        put(name, ("time",), mean, units, f"{long_name}, ensemble mean")
        put(f"{name}_std", ("time",), spread, units, f"{long_name}, spread between runs")
        if name not in PAPER_SERIES:
            continue
        plotted, plotted_mean, plotted_units = per_run, mean, units
        if name in NORMALISED:
            plotted, initial = ts.normalise_by_initial(per_run, times, normalisation_span)
            plotted_mean, plotted_units = ts.ensemble(plotted)[0], "1"
            put(f"{name}_initial", ("run",), initial, units,
                f"{long_name}, mean over the first {normalisation_span:g} s (normaliser)")
            put(f"{name}_normalised", ("time",), plotted_mean, "1",
                f"{long_name} / its value near t = 0, ensemble mean")
        smooth_runs = ts.gaussian_smooth(plotted, times, smoothing_window)
        smooth = ts.gaussian_smooth(plotted_mean, times, smoothing_window)
        norm = int(name in NORMALISED)
        put(f"{name}_smooth", ("time",), smooth, plotted_units,
            f"{long_name}{' / value near t = 0' if norm else ''}, ensemble mean smoothed "
            f"({smoothing_window:g} s Gaussian)", normalised=norm)
        put(f"{name}_smooth_std", ("time",), ts.ensemble(smooth_runs)[1], plotted_units,
            f"spread between the smoothed runs of {name}_smooth", normalised=norm)
        if name in EXTREMES:
            # Searched only where the measure is defined (Phi is not while phi_tank = 0).
            kind, value_name, time_name, label = EXTREMES[name]
            defined = np.isfinite(plotted)
            searched_runs = np.where(defined, smooth_runs, np.nan)
            value, at = ts.extreme(times, np.where(defined.any(axis=0), smooth, np.nan), kind,
                                   extremes_window)
            put(value_name, (), value, plotted_units,
                f"{label}: {kind} of {name}_smooth", normalised=norm)
            put(time_name, (), at, "s", f"tau*: time of {label}")
            per_run_extremes = [ts.extreme(times, s, kind, extremes_window)
                                for s in searched_runs]
            put(f"{value_name}_run", ("run",), np.array([v for v, _ in per_run_extremes]),
                plotted_units, f"{label} of each smoothed run", normalised=norm)
            put(f"{time_name}_run", ("run",), np.array([t for _, t in per_run_extremes]),
                "s", f"tau*: time of {label} in each smoothed run")
            if name == "R":
                absolute = ts.gaussian_smooth(mean, times, smoothing_window)
                at_k = np.flatnonzero(times == at)
                put("R_min_absolute", (), float(absolute[at_k[0]]) if at_k.size else np.nan,
                    "m", "smoothed ensemble-mean R (not normalised) at tau_R")

    # Cluster-size distribution: each frame a distribution over its clusters; the frames
    # (of all runs) in the window are averaged with equal weight.
    width = max(r.size_counts.shape[1] for r in runs)
    sizes = np.arange(1, width)
    csd_runs = np.zeros((len(runs), width))
    frames_used = np.zeros(len(runs))
    csd_sum = np.zeros((n_t, width))
    csd_frames = np.zeros(n_t)
    for k, (r, p) in enumerate(zip(runs, places)):
        csd_runs[k, :r.size_counts.shape[1]] = ts.windowed_distribution(r.size_counts,
                                                                        r.times, csd_window)
        clusters = r.size_counts.sum(axis=1)
        frames_used[k] = np.count_nonzero(ts.in_window(r.times, csd_window) & (clusters > 0))
        for start in range(0, r.times.size, FRAME_CHUNK):
            chunk = slice(start, start + FRAME_CHUNK)
            has = clusters[chunk] > 0
            rows = p[chunk][has]
            csd_sum[rows, :r.size_counts.shape[1]] += (r.size_counts[chunk][has]
                                                       / clusters[chunk][has, None])
            csd_frames[rows] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        ensemble_csd = (np.nansum(csd_runs * frames_used[:, None], axis=0)
                        / frames_used.sum()) if frames_used.sum() else np.full(width, np.nan)
    # rho_c(K, t) in time bins (files stay small): the mean over the bin's (run, frame)
    # samples, so csd is the sample-weighted mean of the bins that tile its window.
    bin_of, bin_centres, bin_width = ts.time_bins(times)
    binned_sum = np.zeros((bin_centres.size, width))
    binned_samples = np.zeros(bin_centres.size)
    np.add.at(binned_sum, bin_of, csd_sum)
    np.add.at(binned_samples, bin_of, csd_frames)
    with np.errstate(invalid="ignore", divide="ignore"):
        binned_csd = binned_sum / binned_samples[:, None]
    window_text = f"{csd_window[0]:g}-{csd_window[1]:g} s"
    put("csd", ("cluster_size",), ensemble_csd[1:], "1",
        f"rho_c(K): fraction of clusters of size K, averaged over {window_text} and the runs")
    put("csd_run", ("run", "cluster_size"), csd_runs[:, 1:], "1",
        f"rho_c(K) of each run over {window_text}")
    put("csd_over_time", ("csd_time", "cluster_size"), binned_csd[:, 1:], "1",
        f"rho_c(K, t): fraction of clusters of size K, averaged over the frames of a "
        f"{bin_width:g} s time bin and the runs")
    put("csd_time_samples", ("csd_time",), binned_samples, "1",
        "(run, frame) samples with clusters averaged in each time bin of csd_over_time")
    for name in WINDOWED:
        per_run = data[f"{name}_run"][1]
        mean, std = ts.windowed_mean(per_run, times, csd_window)
        put(f"{name}_window", (), mean, "1",
            f"{SERIES[name][1]}, mean over {csd_window[0]:g}-{csd_window[1]:g} s and the runs")
        put(f"{name}_window_std", (), std, "1",
            f"{SERIES[name][1]}, standard deviation over the window and the runs")

    density_runs = np.stack([r.density for r in runs])
    put("density_run", ("run", "y", "x"), density_runs, "m-2",
        "time-averaged agent density of each run")
    put("density", ("y", "x"), ts.ensemble(density_runs)[0], "m-2",
        "rho-bar(x): agent density averaged over time and runs")
    put("solid", ("y", "x"), tank.solid.astype(np.int8), "1", "solid (wall) cell mask")
    put("run_file", ("run",), np.array([r.source for r in runs], dtype=object), "",
        "analysed run file")
    put("seed", ("run",), np.array([r.seed for r in runs], dtype=np.int64), "1", "run seed")

    coords = {
        "time": ("time", times, {"units": "s", "long_name": "time"}),
        "run": ("run", np.arange(len(runs), dtype=np.int32)),
        "csd_time": ("csd_time", bin_centres, {"units": "s", "long_name": "centre of the "
                     "time bin of csd_over_time", "bin_width": bin_width}),
        "cluster_size": ("cluster_size", sizes.astype(np.int32),
                         {"units": "1", "long_name": "K: agents in a cluster"}),
        "x_centre": ("x", tank.x_centres, {"units": "m", "long_name": "x of cell centres"}),
        "y_centre": ("y", tank.y_centres, {"units": "m", "long_name": "y of cell centres"}),
    }
    attrs = {
        "title": "jelly-twin swarm statistics",
        "n_runs": len(runs),
        "n_nearest": n_nearest,
        "m_nearest": m_nearest,
        "cluster_radius": cluster_radius,
        "cluster_radius_units": "m",
        "csd_window": np.array(csd_window, dtype=np.float64),
        "density_window": (np.array(density_window, dtype=np.float64)
                           if density_window is not None else "all frames"),
        "smoothing_window": smoothing_window,
        "smoothing": "Gaussian kernel (Nadaraya-Watson), standard deviation smoothing_window s",
        "normalisation_span": normalisation_span,
        "extremes_window": (np.array(extremes_window, dtype=np.float64)
                            if extremes_window is not None else "all frames"),
        "tank_size": tank.size,
        "mean_cluster_size_weighting": "mean_cluster_size: per cluster (N / N_clusters); "
                                       "mean_cluster_size_per_agent: per agent "
                                       "(sum K^2 / sum K)",
        "code_versions": ", ".join(sorted({r.code_version for r in runs})),
    }
    return xr.Dataset(data, coords, attrs)


def analyze_runs(paths: Sequence[str | Path | xr.Dataset], *,
                 cluster_radius: float | None = None, n_nearest: int | None = None,
                 m_nearest: int | None = None, voronoi: bool = True,
                 positions_only: bool = False,
                 csd_window: tuple[float, float] | None = None,
                 smoothing_window: float | None = None,
                 normalisation_span: float | None = None,
                 density_window: tuple[float, float] | None = None,
                 extremes_window: tuple[float, float] | None = None,
                 log=None) -> xr.Dataset:
    """Analyse run files (or run datasets, e.g. imported tracks) as one ensemble of M runs;
    see :func:`combine_runs`.

    Imported tracks (attribute ``tracked``) are analysed positions only.
    Settings left None are chosen for the first run by :class:`.AnalysisSettings` (the
    paper's values where they suit it); each choice that departs from them is logged and
    kept in the attribute ``chosen_defaults``.
    ``log`` (a callable taking a line) reports progress."""
    runs = []
    settings = AnalysisSettings(cluster_radius, n_nearest, m_nearest,
                                None if csd_window is None else tuple(csd_window),
                                smoothing_window, normalisation_span)
    for path in paths:
        started = wallclock.perf_counter()
        source = str(path.attrs.get("source", "run")) if isinstance(path, xr.Dataset) \
            else str(path)
        with (contextlib.nullcontext(path) if isinstance(path, xr.Dataset)
              else open_run(path)) as ds:
            note = incomplete_note(ds, source)
            if note and log:
                log(note)
            if not runs:
                x = run_variable(ds, "x", source).values  # first: a file that is no run
                size, _ = run_tank(ds, source, need_solid=False)
                settings = settings.resolved(DataShape.of(size, x, run_times(ds, source)))
                for line in settings.warnings:
                    if log:
                        log(f"{source}: {line}")
            tracked = bool(ds.attrs.get("tracked")) and "tracer" not in ds.variables
            runs.append(analyze_run(ds, source=source, n_nearest=settings.n_nearest,
                                    m_nearest=settings.m_nearest,
                                    cluster_radius=settings.cluster_radius, voronoi=voronoi,
                                    positions_only=positions_only or tracked,
                                    density_window=density_window))
        if log:
            r = runs[-1]
            missing = int(np.nansum(r.series["n_missing"]))
            log(f"{source}: {r.times.size} frames in {wallclock.perf_counter() - started:.1f} s"
                + (f", {missing} lost positions excluded" if missing else ""))
    metrics = combine_runs(runs, cluster_radius=settings.cluster_radius,
                           n_nearest=settings.n_nearest, m_nearest=settings.m_nearest,
                           csd_window=settings.csd_window,
                           smoothing_window=settings.smoothing_window,
                           normalisation_span=settings.normalisation_span,
                           density_window=density_window, extremes_window=extremes_window)
    metrics.attrs["chosen_defaults"] = "; ".join(settings.warnings) or "the paper's"
    return metrics


def write_metrics(metrics: xr.Dataset, path: str | Path) -> Path:
    """Write the metrics dataset to NetCDF (compressed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    encoding = {name: {"zlib": True, "complevel": 4} for name, v in metrics.data_vars.items()
                if v.dtype.kind in "fi" and v.ndim >= 1}
    with _local_file_lock():
        metrics.to_netcdf(path, encoding=encoding)
    return path


def _local_file_lock():
    """While a dask-distributed client is active (on a sweep's workers, or with a scheduler
    given), xarray guards every write with a distributed lock: a round trip to the scheduler
    for each variable, longer than the analysis of a short run.
    Each file here is written by one process: dask's synchronous scheduler makes xarray take
    a thread lock instead. The data are numpy arrays, so nothing is computed by dask."""
    try:
        import dask
    except ImportError:
        return contextlib.nullcontext()
    return dask.config.set(scheduler="synchronous")
