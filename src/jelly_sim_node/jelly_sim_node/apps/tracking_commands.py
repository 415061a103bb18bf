"""``jelly-sim import`` (a tracking source -> a positions-only run file) and ``jelly-sim
compare`` (a simulated run against a run file or a tracking source -> the live comparison's
distances in batch, a comparison file and an overlay picture), over
``jelly_analysis_node.tracked_runs`` and ``jelly_analysis_node.batch_comparison``."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from jelly_analysis_node.analysis_defaults import AnalysisSettings, DataShape
from jelly_analysis_node.analyze import write_metrics
from jelly_analysis_node.batch_comparison import (
    compare_runs,
    overlay_dataset,
    same_tank,
    summary_lines,
)
from jelly_analysis_node.comparison import DEFAULT_WINDOW
from jelly_analysis_node.run_files import RunFileError, open_run, run_tank, run_times, run_variable
from jelly_sim_node.apps.options import add_quiet
from jelly_sim_node.apps.tracking_source import (
    TRACKING_ERRORS,
    add_tracking_args,
    import_source,
    is_tracking_source,
)
from jelly_sim_node.io.output_files import OVERWRITE_HELP, check_outputs, staged


def _fail(command: str, err: Exception) -> int:
    print(f"jelly-sim {command}: {err}", file=sys.stderr)
    return 2


def cmd_import(args: argparse.Namespace) -> int:
    """``jelly-sim import``: tracking source -> RUN.nc. Returns the exit code."""
    out = check_outputs({"--out": args.out}, {"tracks": args.tracks,
                                              "--calibration": args.calibration},
                        overwrite=args.overwrite)["--out"]
    if not is_tracking_source(args.tracks):
        return _fail("import", ValueError(f"{args.tracks}: a NetCDF file, not a tracking "
                                          "source (`jelly-sim analyze` reads it as it is)"))
    try:
        run = import_source(args.tracks, args)
    except TRACKING_ERRORS as err:
        return _fail("import", err)
    with staged({"out": out}) as part:
        write_metrics(run, part["out"])
    if not args.quiet:
        a = run.attrs
        print(f"wrote {out}: {a['format']}, {run.sizes['time']} frames x {run.sizes['agent']} "
              f"ids over {float(run['time'][-1]):.4g} s, {a['qa_observed_points']} positions "
              f"({a['qa_missing_points']} missing, {a['qa_id_switches']} suspected id "
              f"switches, {a.get('qa_outside_tank', 0)} outside the tank)")
        for note in filter(None, a["qa_notes"].split("; ")):
            print(f"  note: {note}")
    return 0


def _observed_run(path: str, args: argparse.Namespace, sim) -> tuple:
    """(run dataset, its name) of OBSERVED: a run file as it is, a tracking source imported
    into the simulation's tank (its size unless the options say another; its grid)."""
    if not is_tracking_source(path):
        return open_run(path), path
    size, solid = run_tank(sim, args.sim, need_solid=False)
    return import_source(path, args, default_size=size, cells=solid.shape[0]), path


def cmd_compare(args: argparse.Namespace) -> int:
    """``jelly-sim compare``: SIM.nc against OBSERVED -> COMPARISON.nc (and a picture)."""
    outputs = check_outputs({"--out": args.out, "--png": args.png},
                            {"SIM": args.sim, "OBSERVED": args.observed,
                             "--calibration": args.calibration}, overwrite=args.overwrite)
    log = (lambda line: None) if args.quiet else (lambda line: print(line, file=sys.stderr))
    try:
        if is_tracking_source(args.sim):
            raise RunFileError(f"{args.sim}: SIM must be a run file (`jelly-sim run`)")
        with open_run(args.sim) as sim:
            run_variable(sim, "x", args.sim)  # first: a NetCDF file that is no run file
            observed, name = _observed_run(args.observed, args, sim)
            with observed:
                size, _ = same_tank(sim, observed, args.sim, name)
                shapes = [DataShape.of(size, run_variable(ds, "x", src).values,
                                       run_times(ds, src))
                          for ds, src in ((observed, name), (sim, args.sim))]
                shape = DataShape(size, min(s.animals for s in shapes), shapes[0].start,
                                  shapes[0].end)
                settings = AnalysisSettings(args.rc, args.n_nearest, args.m_nearest,
                                            csd_window=(0.0, 0.0), smoothing_window=0.0,
                                            normalisation_span=0.0).resolved(shape)
                for line in settings.warnings:
                    log(f"{name}: {line}")
                result = compare_runs(sim, observed, cluster_radius=settings.cluster_radius,
                                      n_nearest=settings.n_nearest,
                                      m_nearest=settings.m_nearest, window=args.window,
                                      sim_source=args.sim, observed_source=name)
    except (*TRACKING_ERRORS, RunFileError, ValueError) as err:
        return _fail("compare", err)
    longest = max(s.duration for s in shapes)
    if result.attrs["overlap"] < 0.5 * longest:
        log(f"jelly-sim compare: the runs overlap for {result.attrs['overlap']:.3g} s of "
            f"{longest:.3g} s; only the overlap is compared")
    with staged({"out": outputs["--out"], "png": outputs.get("--png")}) as part:
        write_metrics(result, part["out"])
        if part["png"] is not None:
            from jelly_analysis_node.figures.fit_quality import fit_quality_figure

            fit_quality_figure(overlay_dataset(result), part["png"],
                               title=f"{args.sim} (simulation) vs {name} (observed)")
    if not args.quiet:
        print("\n".join(summary_lines(result)))
        print(f"wrote {outputs['--out']}" + (f" and {outputs['--png']}" if args.png else ""))
    if not np.isfinite(result["R_difference"].values).any():
        log("jelly-sim compare: R is undefined in every compared frame (too few animals "
            "for --n?)")
    return 0


def register_cli(sub) -> None:
    """Add the ``import`` and ``compare`` subcommands."""
    p = sub.add_parser(
        "import", help="a tracking file -> a positions-only run file",
        description="Read a tracking source (TRex, idtracker.ai, FastTrack, SLEAP, CSV, MOT) "
                    "into tank metres and write it as a positions-only run file, the QA "
                    "counts as attributes; `jelly-sim analyze` and `jelly-sim compare` read "
                    "it (they also take the tracking source directly).")
    p.add_argument("tracks", metavar="TRACKS", help="tracking file or folder")
    add_tracking_args(p, cells=True)
    p.add_argument("--out", required=True, metavar="RUN.nc", help="output run file")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    add_quiet(p, "print nothing but errors")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser(
        "compare", help="a simulated run against an observed one -> distances",
        description="Compare a run file of the simulation with an observation (a run file "
                    "or a tracking source, imported into the simulation's tank): the live "
                    "comparison's differences of R, Hex and <K> and distances between the "
                    "cluster-size distributions and density maps, at every frame of the "
                    "overlap (the observed clock shifted to start with the simulation), "
                    "printed and written to COMPARISON.nc, with an overlay picture.")
    p.add_argument("sim", metavar="SIM.nc", help="run file of the simulation")
    p.add_argument("observed", metavar="OBSERVED", help="run file or tracking source")
    add_tracking_args(p)
    p.add_argument("--out", required=True, metavar="COMPARISON.nc", help="output NetCDF file")
    p.add_argument("--png", metavar="COMPARISON.png",
                   help="also draw the observed curves against the simulation's")
    p.add_argument("--window", type=float, default=DEFAULT_WINDOW, metavar="S",
                   help=f"sliding window [s] of the CSD and density distances (default "
                        f"{DEFAULT_WINDOW:g}, as the analysis node's comparison_window)")
    p.add_argument("--rc", type=float, default=None, metavar="M",
                   help="cluster radius R_c [m] (default: as `analyze` chooses for the "
                        "observed tank)")
    p.add_argument("--n", dest="n_nearest", type=int, default=None, metavar="N",
                   help="nearest neighbours n of R_n (default 6, fewer for few animals)")
    p.add_argument("--m", dest="m_nearest", type=int, default=None, metavar="N",
                   help="nearest neighbours m of Hex_m (default 24, fewer for few animals)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    add_quiet(p, "print nothing but errors")
    p.set_defaults(func=cmd_compare)
