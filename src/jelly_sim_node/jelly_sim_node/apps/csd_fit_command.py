"""``jelly-sim csd-fit``: the maximum-likelihood log-normal of the cluster-size distribution
of each point and averaging window of a sweep (or of a metrics file), per cluster and per
agent, in ln and log10 units, with intervals from a bootstrap over the runs; beside them the
mean size, our K95 and the paper's "average cluster size in the 95 % percentile" (the mean
size of the clusters above the 95th percentile). Library:
``jelly_analysis_node.statistics.size_distribution``.

The per-run distributions of every window come from the tasks' metrics files listed in the
sweep folder's sweep.json (``runs/<point>/run_XX.metrics.nc``, raw cluster-size counts), so
a sweep still running is fitted on the runs done; without them only the CSD window of
results.nc has per-run distributions (``csd_run``) and the named windows are fitted without
an interval.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jelly_analysis_node.figures.results import (
    FigureError,
    axes_of,
    open_results,
    point_config,
    point_iter,
    select,
    windows,
)
from jelly_analysis_node.statistics import size_distribution as sd
from jelly_sim_node.io.output_files import OVERWRITE_HELP, check_outputs, staged

CLUSTERING = "clustering"  # the name figures.results.windows gives the CSD window


class CsdFitError(ValueError):
    """Input the command cannot fit (one line, naming the culprit)."""


@dataclass
class PointCsd:
    """One point's per-run CSDs: window name -> ((R, K) rho_c per run on K = 1.., (R,)
    weights: the frames with clusters in the window)."""

    coords: dict[str, Any]
    k_max: int
    windows: dict[str, tuple[float, float]]
    runs: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def _first_line(err: Exception) -> str:
    """An error's first line (netCDF and xarray messages run on with advice)."""
    return str(err).splitlines()[0] if str(err) else type(err).__name__


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float, np.number)) and isinstance(b, (int, float, np.number)):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-15)
    return str(a) == str(b)


def _sweep_info(folder: Path) -> dict[str, Any] | None:
    """sweep.json of a sweep folder (its grid, analysis windows and task table), or None."""
    table = folder / "sweep.json"
    try:
        return json.loads(table.read_text()) if table.exists() else None
    except (OSError, ValueError) as err:
        raise CsdFitError(f"{table}: not a readable sweep table ({_first_line(err)})") from err


def _points_from_tasks(folder: Path, info: dict[str, Any],
                       selection: dict[str, str]) -> list[PointCsd] | None:
    """The points of a sweep from its finished tasks' metrics files (None if there are
    none): works while the sweep still runs, results.nc not needed."""
    from jelly_sim_node.apps.sweep.tasks import read_task_file

    tasks = [t for t in info.get("tasks", []) if (folder / t["metrics_file"]).exists()]
    if not tasks:
        return None
    grid = {axis["name"]: axis["values"] for axis in info.get("grid", [])}
    wanted = {}
    for axis, text in selection.items():
        if axis not in grid:
            raise CsdFitError(f"'{axis}' is not an axis of the sweep "
                              f"({', '.join(grid) or 'none'})")
        numeric = all(isinstance(v, (int, float)) for v in grid[axis])
        try:
            wanted[axis] = float(text) if numeric else text
        except ValueError as err:
            raise CsdFitError(f"--select {axis}={text}: not a number") from err
        if not any(_same(v, wanted[axis]) for v in grid[axis]):
            raise CsdFitError(f"--select {axis}={text}: not a value of the sweep "
                              f"({', '.join(str(v) for v in grid[axis])})")
    analysis = info.get("analysis", {})
    named = {CLUSTERING: tuple(analysis["csd_window"]),
             **{k: tuple(v) for k, v in (analysis.get("windows") or {}).items()}}
    by_point: dict[int, list[dict[str, Any]]] = {}
    for task in tasks:
        if all(_same(task["params"][a], v) for a, v in wanted.items()):
            by_point.setdefault(task["point"], []).append(task)
    points = []
    for index in sorted(by_point):
        series, k_max = [], 0
        for task in by_point[index]:
            path = folder / task["metrics_file"]
            try:
                run, _, attrs = read_task_file(path)
                k_max = max(k_max, int(json.loads(attrs["task_config"])["agents"]["n"]))
            except (OSError, KeyError, ValueError) as err:
                raise CsdFitError(f"{path}: not a readable task metrics file "
                                  f"({_first_line(err)})") from err
            series.append((run.size_counts, run.times))
        point = PointCsd(dict(by_point[index][0]["params"]), k_max, named)
        for name, window in named.items():
            point.runs[name] = sd.run_window_distributions(series, window)
        points.append(point)
    if not points:
        raise CsdFitError(f"{folder}: no finished run at the selected points")
    return points


def _from_results_point(sub, point: PointCsd) -> None:
    """No task files: csd_run for the CSD window, the pooled csd_<name> for the others."""
    done = np.asarray(sub["done"].values).astype(bool)
    rho = np.nan_to_num(np.asarray(sub["csd_run"].values, dtype=float)[done])
    point.runs[CLUSTERING] = (rho, np.ones(rho.shape[0]))
    for name in point.windows:
        if name != CLUSTERING and f"csd_{name}" in sub:
            pooled = np.nan_to_num(np.asarray(sub[f"csd_{name}"].values, dtype=float))
            point.runs[name] = (pooled[None, :], np.ones(1))


def load_points(path: str | Path, selection: dict[str, str] | None = None) -> list[PointCsd]:
    """Every point of a sweep (its folder or results.nc: from the tasks' metrics files when
    there are any, else from results.nc), or the one ensemble of a metrics file written by
    ``jelly-sim analyze``, with its per-run CSDs per window."""
    import xarray as xr

    path, selection = Path(path), selection or {}
    if not path.exists():
        raise CsdFitError(f"{path}: no such results or metrics file")
    folder = path if path.is_dir() else path.parent
    info = _sweep_info(folder)
    if path.is_dir() and info is not None:
        points = _points_from_tasks(folder, info, selection)
        if points is not None:
            return points
    results = path / "results.nc" if path.is_dir() else path
    try:
        with xr.open_dataset(results, decode_times=False) as ds:
            if "axes" not in ds.attrs or "done" not in ds:
                if "csd_run" not in ds or "csd_window" not in ds.attrs:
                    raise CsdFitError(f"{results}: neither sweep results nor a metrics file "
                                      f"(no 'axes' attribute, no csd_run)")
                return [_metrics_point(ds.load())]
    except (OSError, ValueError) as err:
        if isinstance(err, CsdFitError):
            raise
        raise CsdFitError(f"{results}: not a readable NetCDF file ({_first_line(err)})"
                          ) from err
    if info is not None and not path.is_dir():
        points = _points_from_tasks(folder, info, selection)
        if points is not None:
            return points
    try:
        ds = open_results(results)
        ds = select(ds, _parse_selection(ds, selection), strict=True)
    except FigureError as err:
        raise CsdFitError(str(err).removeprefix("figures: ")) from err
    named = windows(ds)
    points = []
    for _, sub in point_iter(ds, axes_of(ds)):
        if not np.asarray(sub["done"].values).any():
            continue
        full = {a: sub[a].item() for a in axes_of(ds)}
        point = PointCsd(full, int(point_config(sub)["agents"]["n"]), named)
        _from_results_point(sub, point)
        points.append(point)
    if not points:
        raise CsdFitError(f"{results}: no finished run to fit")
    return points


def _parse_selection(ds, selection: dict[str, str]) -> dict[str, Any]:
    out = {}
    for axis, text in selection.items():
        if axis in ds.coords and ds[axis].dtype.kind in "iuf":
            try:
                out[axis] = float(text)
            except ValueError as err:
                raise CsdFitError(f"--select {axis}={text}: not a number") from err
        else:
            out[axis] = text
    return out


def _metrics_point(ds) -> PointCsd:
    window = tuple(float(v) for v in np.atleast_1d(ds.attrs["csd_window"])[:2])
    n_agents = np.asarray(ds["n_agents"].values) if "n_agents" in ds else np.zeros(1)
    k_max = max(int(np.nanmax(n_agents)) if np.isfinite(n_agents).any() else 0,
                ds.sizes["cluster_size"])
    rho = np.nan_to_num(np.asarray(ds["csd_run"].values, dtype=float))
    point = PointCsd({}, k_max, {CLUSTERING: window})
    point.runs[CLUSTERING] = (rho, np.ones(rho.shape[0]))
    return point


def fit_rows(points: list[PointCsd], chosen: list[str] | None = None, n_boot: int = 200,
             level: float = 0.95, seed: int = 0) -> list[dict[str, Any]]:
    """One row per point, window and weighting: the SUMMARY numbers with their intervals."""
    rows = []
    for point in points:
        names = chosen or list(point.runs)
        for name in names:
            if name not in point.runs:
                raise CsdFitError(f"--window {name}: not a window of the results "
                                  f"({', '.join(point.runs)})")
            per_run, weights = point.runs[name]
            if not (weights > 0).any():
                continue
            for weighting in sd.WEIGHTINGS:
                def statistic(rho, weighting=weighting, k_max=point.k_max):
                    return sd.summarise(rho, weighting, k_max)

                value = statistic(sd.pooled(per_run, weights))
                low, high = sd.bootstrap_runs(per_run, weights, statistic, n_boot, level, seed)
                rows.append({"point": point.coords, "window": name,
                             "window_s": list(point.windows[name]), "weighting": weighting,
                             "runs": int((weights > 0).sum()), "k_max": point.k_max,
                             **{k: _number(v) for k, v in zip(sd.SUMMARY, value)},
                             **{f"{k}_interval": [_number(a), _number(b)]
                                for k, a, b in zip(sd.SUMMARY, low, high)}})
    return rows


def _number(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _cell(row: dict[str, Any], key: str, digits: int = 2) -> str:
    value = row[key]
    if value is None:
        return "-"
    low, high = row[f"{key}_interval"]
    text = f"{value:.{digits}f}"
    return text if low is None else f"{text} [{low:.{digits}f}, {high:.{digits}f}]"


def _paper_cell(row: dict[str, Any], reading: str) -> str:
    fit, paper = row["log_likelihood"], row[f"paper_{reading}_log_likelihood"]
    return "-" if fit is None or paper is None else f"{paper - fit:.3f}"


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table (intervals in brackets; Delta ln L: the mean
    log-likelihood of the data under the paper's reading minus under the fit)."""
    head = ["point", "window", "weighting", "runs", "mu (ln)", "sigma (ln)", "mu (log10)",
            "sigma (log10)", "N-bar", "K95", "mean above 95 %", "dlnL paper ln",
            "dlnL paper log10"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        t0, t1 = row["window_s"]
        cells = [", ".join(f"{a}={v:g}" if isinstance(v, float) else f"{a}={v}"
                           for a, v in row["point"].items()) or "-",
                 f"{row['window']} {t0:g}-{t1:g} s", row["weighting"], str(row["runs"]),
                 _cell(row, "mu"), _cell(row, "sigma"), _cell(row, "mu_log10"),
                 _cell(row, "sigma_log10"), _cell(row, "mean_size"), _cell(row, "k95", 0),
                 _cell(row, "tail_mean_95", 1), _paper_cell(row, "ln"),
                 _paper_cell(row, "log10")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cmd_csd_fit(args: argparse.Namespace) -> int:
    """``jelly-sim csd-fit``: results.nc or METRICS.nc -> table (and JSON). Exit code."""
    out = check_outputs({"--json": args.json}, {"results": args.results},
                        overwrite=args.overwrite).get("--json")
    try:
        if args.bootstrap < 0:
            raise CsdFitError(f"--bootstrap {args.bootstrap}: must be >= 0")
        if not 0 < args.level < 1:
            raise CsdFitError(f"--level {args.level:g}: must lie between 0 and 1")
        selection = {}
        for text in args.select or []:
            axis, sep, value = text.partition("=")
            if not sep or not axis:
                raise CsdFitError(f"--select {text}: expected AXIS=VALUE")
            selection[axis] = value
        points = load_points(args.results, selection)
        rows = fit_rows(points, args.window, args.bootstrap, args.level, args.seed)
    except (CsdFitError, sd.SizeDistributionError) as err:
        print(f"jelly-sim csd-fit: {err}", file=sys.stderr)
        return 2
    print(markdown_table(rows))
    if out is not None:
        report = {"results": str(args.results), "bootstrap": args.bootstrap,
                  "level": args.level, "seed": args.seed,
                  "paper_readings": {k: list(v) for k, v in sd.PAPER_READINGS.items()},
                  "definitions": _DEFINITIONS, "rows": rows}
        with staged({"json": out}) as part:
            part["json"].write_text(json.dumps(report, indent=1))
        print(f"wrote {out}", file=sys.stderr)
    return 0


_DEFINITIONS = {
    "mu, sigma": "maximum-likelihood discrete log-normal P(K) ~ exp(-(ln K - mu)^2 / "
                 "(2 sigma^2)) / K on K = 1..k_max (k_max = N), ln units; _log10: / ln 10",
    "cluster": "rho_c(K), fraction of clusters of size K, frames and runs pooled",
    "agent": "K rho_c(K) / sum K rho_c(K): the size of the cluster a random agent is in",
    "mean_size": "mean of the row's distribution (N-bar per cluster or per agent)",
    "k95": "smallest K with at least 95 % of the row's weight at sizes <= K",
    "tail_mean_95": "mean size of the top 5 % of the row's weight (the largest clusters)",
    "log_likelihood": "mean ln P(K) of the data under the fit; paper_*: under the paper's "
                      "reading (mean 0.3, sd 0.45 in ln or in log10 units)",
    "interval": "percentile bootstrap over the runs (resampled with replacement, refitted)",
}


def register_cli(subparsers) -> None:
    """Add ``csd-fit`` to an argparse subparsers object (sets ``func``)."""
    p = subparsers.add_parser(
        "csd-fit", help="maximum-likelihood log-normal fits of the CSDs -> table",
        description="Fit a discrete log-normal by maximum likelihood to the cluster-size "
                    "distribution of every point and averaging window, per cluster and per "
                    "agent, with bootstrap intervals over the runs; print a markdown table "
                    "(mu, sigma in ln and log10 units, N-bar, K95, the mean size above the "
                    "95th percentile, the paper's readings' log-likelihood).")
    p.add_argument("results", metavar="RESULTS",
                   help="a sweep folder or its results.nc, or a METRICS.nc of `analyze`")
    p.add_argument("--window", action="append", metavar="NAME",
                   help="averaging window to fit (repeatable; default all: clustering and "
                        "the sweep's named windows)")
    p.add_argument("--select", action="append", metavar="AXIS=VALUE",
                   help="fit only the points with this axis value (repeatable)")
    p.add_argument("--bootstrap", type=int, default=200, metavar="N",
                   help="bootstrap resamples of the runs (default 200; 0: no intervals)")
    p.add_argument("--level", type=float, default=0.95,
                   help="confidence level of the intervals (default 0.95)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the bootstrap (default 0)")
    p.add_argument("--json", metavar="OUT.json", help="also write the rows as JSON")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=cmd_csd_fit)
