"""The analysis commands of ``jelly-sim``: ``analyze`` (run files -> METRICS.nc), ``plot``
(METRICS.nc -> PNG) and ``figures`` (sweep results -> the paper's panels as PNG), over the
library functions of ``jelly_analysis_node.analyze`` and ``jelly_analysis_node.figures``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from jelly_analysis_node import timeseries as ts
from jelly_analysis_node.analysis_defaults import SMALL_TANK
from jelly_analysis_node.analyze import analyze_runs, write_metrics
from jelly_analysis_node.figures.metrics import plot_metrics
from jelly_analysis_node.figures.panels import DPI, PANELS, make_figures
from jelly_analysis_node.figures.results import FigureError
from jelly_analysis_node.run_files import RunFileError
from jelly_analysis_node.statistics import DEFAULT_CLUSTER_RADIUS_RULE, M_NEAREST, N_NEAREST
from jelly_sim_node.apps.options import add_quiet
from jelly_sim_node.apps.tracking_source import (
    TRACKING_ERRORS,
    add_tracking_args,
    import_source,
    is_tracking_source,
)
from jelly_sim_node.io.output_files import (
    OVERWRITE_HELP,
    OutputError,
    check_outputs,
    staged,
    staged_folder,
)


def cmd_analyze(args: argparse.Namespace) -> int:
    """``jelly-sim analyze``: run files -> METRICS.nc. Returns the exit code."""
    log = (lambda line: None) if args.quiet else (lambda line: print(line, file=sys.stderr))
    out = check_outputs({"--out": args.out},
                        {f"run file {k + 1}": run for k, run in enumerate(args.runs)},
                        overwrite=args.overwrite)["--out"]
    tracked = [is_tracking_source(run) for run in args.runs]
    try:
        runs = [import_source(run, args) if is_tracked else run
                for run, is_tracked in zip(args.runs, tracked, strict=True)]
        metrics = analyze_runs(
            runs, cluster_radius=args.rc, n_nearest=args.n_nearest,
            m_nearest=args.m_nearest, voronoi=not args.no_voronoi,
            positions_only=args.positions_only or any(tracked),
            csd_window=tuple(args.window) if args.window else None,
            smoothing_window=args.smoothing, normalisation_span=args.normalisation_span,
            density_window=tuple(args.density_window) if args.density_window else None,
            extremes_window=tuple(args.extremes_window) if args.extremes_window else None,
            log=log)
        metrics.attrs["history"] = "jelly-sim analyze " + " ".join(
            str(r) for r in args.runs)
        with staged({"out": out}) as part:
            write_metrics(metrics, part["out"])
    except (RunFileError, *TRACKING_ERRORS, ValueError) as err:
        print(f"jelly-sim analyze: {err}", file=sys.stderr)
        return 2
    if not np.isfinite(metrics["csd"].values).any():
        window = metrics.attrs["csd_window"]
        print(f"jelly-sim analyze: no frame with agents in the window {window[0]:g}-"
              f"{window[1]:g} s: the CSD and windowed cluster sizes are NaN "
              f"(set --window)", file=sys.stderr)
    if not args.quiet:
        print(f"wrote {args.out}: {metrics.sizes['run']} run(s), {metrics.sizes['time']} "
              f"frames, R_c = {metrics.attrs['cluster_radius']:g} m")
        for value_name, time_name in (("R_min", "tau_R"), ("hex_max", "tau_hex"),
                                      ("tracer_ratio_max", "tau_tracer_ratio")):
            if time_name == "tau_tracer_ratio" and not np.isfinite(metrics[value_name]):
                continue  # positions only: no tracer
            print(f"  {value_name} = {float(metrics[value_name]):.4g} at "
                  f"{time_name} = {float(metrics[time_name]):.4g} s")
        print(f"  mean cluster size over the window: "
              f"{float(metrics['mean_cluster_size_window']):.4g} per cluster, "
              f"{float(metrics['mean_cluster_size_per_agent_window']):.4g} per agent")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """``jelly-sim plot``: METRICS.nc -> PNG panels. Returns the exit code."""
    path = Path(args.metrics)
    if not path.exists():
        print(f"jelly-sim plot: {path}: no such metrics file", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else path.parent
    check_outputs({"--out": out}, folders=["--out"])
    return _report_pictures("plot", out, args.overwrite,
                            lambda folder: plot_metrics(path, folder),
                            (RunFileError, OSError, ValueError))


def _report_pictures(command: str, out: Path, overwrite: bool, draw, errors) -> int:
    """Draw into a staging folder of ``out`` (``draw(folder)`` returns the paths), move the
    pictures into ``out`` (replacing files only with --overwrite) and print them; one of
    ``errors`` is the command's one-line message and exit code 2."""
    try:
        with staged_folder(out, command, overwrite) as folder:
            written = [out / Path(p).relative_to(folder) for p in draw(folder)]
    except (*errors, OutputError) as err:
        print(f"jelly-sim {command}: {err}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path}")
    return 0


def _add_analyze_and_plot(subparsers) -> None:
    p = subparsers.add_parser(
        "analyze", help="swarm statistics of run files -> METRICS.nc",
        description="Compute the paper's swarm statistics (R, Hex, tracer ratio, clusters, "
                    "density) for each frame of the run files, average them over the runs "
                    "as one ensemble, smooth, and write METRICS.nc.")
    p.add_argument("runs", nargs="+", metavar="RUN.nc",
                   help="run files of one ensemble, or tracking sources (imported as "
                        "`jelly-sim import` does, with the options below)")
    p.add_argument("--out", required=True, metavar="METRICS.nc", help="output NetCDF file")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--rc", type=float, default=None, metavar="M",
                   help=f"cluster radius R_c [m] (default {DEFAULT_CLUSTER_RADIUS_RULE}: the "
                        f"paper's grid-1 and grid-2 values; in a tank under "
                        f"{SMALL_TANK:g} m the paper's fraction of the animals' spacing)")
    p.add_argument("--window", nargs=2, type=float, default=None, metavar=("T0", "T1"),
                   help="time window [s] of the averaged cluster-size distribution and mean "
                        "cluster sizes (default 30 200; a shorter clip: its last 85%%)")
    p.add_argument("--n", dest="n_nearest", type=int, default=None, metavar="N",
                   help=f"nearest neighbours n of R_n (default {N_NEAREST}; fewer animals: "
                        f"their number - 1)")
    p.add_argument("--m", dest="m_nearest", type=int, default=None, metavar="N",
                   help=f"nearest neighbours m of Hex_m (default {M_NEAREST}; fewer "
                        f"animals: their number - 1)")
    p.add_argument("--smoothing", type=float, default=None, metavar="S",
                   help=f"Gaussian smoothing window (kernel standard deviation) [s] "
                        f"(default {ts.SMOOTHING_WINDOW:g}, at most a tenth of the clip; "
                        f"0 = none)")
    p.add_argument("--normalisation-span", type=float, default=None,
                   metavar="S", help=f"R and Hex are divided by their mean over the first S "
                                     f"seconds (default {ts.NORMALISATION_SPAN:g}, at most a "
                                     f"tenth of the clip)")
    p.add_argument("--density-window", nargs=2, type=float, default=None,
                   metavar=("T0", "T1"), help="time window [s] of the density map "
                                              "(default all frames)")
    p.add_argument("--extremes-window", nargs=2, type=float, default=None,
                   metavar=("T0", "T1"), help="time window [s] searched for R_min, Hex_max, "
                                              "Phi_max and tau* (default all frames)")
    p.add_argument("--positions-only", action="store_true",
                   help="analyse positions alone (tracked footage): no tracer measures, "
                        "'tracer' and 'solid' not needed")
    p.add_argument("--no-voronoi", action="store_true",
                   help="skip the Delaunay (Voronoi) variants of R and Hex")
    add_tracking_args(p, cells=True)
    add_quiet(p, "print nothing but errors")
    p.set_defaults(func=cmd_analyze)

    p = subparsers.add_parser(
        "plot", help="paper-style panels of METRICS.nc -> PNG",
        description="Draw metric-vs-time panels, the cluster-size distribution on log axes "
                    "and the density map of a METRICS.nc written by `analyze`.")
    p.add_argument("metrics", metavar="METRICS.nc")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="folder of the PNG files (default: beside METRICS.nc)")
    p.add_argument("--out-dir", dest="out", help=argparse.SUPPRESS)  # its earlier name
    p.add_argument("--overwrite", action="store_true", help="replace existing pictures")
    p.set_defaults(func=cmd_plot)


def cmd_figures(args: argparse.Namespace) -> int:
    """``jelly-sim figures``: sweep results -> PNG panels. Returns the exit code."""
    check_outputs({"--out": args.out}, {f"results {k + 1}": r for k, r in enumerate(args.results)},
                  folders=["--out"])

    def draw(folder):
        return [path for results in args.results
                for path in make_figures(results, folder, args.panels, dpi=args.dpi,
                                         log=lambda line: print(
                                             line.replace(str(folder), str(args.out)),
                                             file=sys.stderr))]

    return _report_pictures("figures", Path(args.out), args.overwrite, draw, (FigureError,))


def _add_figures(subparsers) -> None:
    p = subparsers.add_parser(
        "figures", help="the paper's figure panels from sweep results -> PNG",
        description="Draw the paper's figure panels (summary against the swept parameter, "
                    "transients, clustering times, CSDs, snapshots, flow, density) from "
                    "the results.nc of `jelly-sim sweep`.")
    p.add_argument("results", nargs="+", metavar="RESULTS",
                   help="sweep output folder(s) or results.nc file(s)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the PNG files")
    p.add_argument("--panels", nargs="+", choices=PANELS, default=None,
                   help="panels to draw (default: the sweep file's figures.panels, else by "
                        "the sweep's shape)")
    p.add_argument("--dpi", type=int, default=DPI, metavar="N",
                   help=f"resolution (default {DPI})")
    p.add_argument("--overwrite", action="store_true", help="replace existing pictures")
    p.set_defaults(func=cmd_figures)


def register_cli(subparsers) -> None:
    """Add the ``analyze``, ``plot`` and ``figures`` subcommands to an argparse subparsers
    object; each sets ``func`` (namespace -> exit code)."""
    _add_analyze_and_plot(subparsers)
    _add_figures(subparsers)
