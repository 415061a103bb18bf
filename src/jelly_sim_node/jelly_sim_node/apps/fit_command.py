"""`jelly-sim fit TRACKS ... --out FIT.yaml`: the twin of the tank a tracking file was
recorded in (see `pipeline.fit_tracks`, the same as a library call)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from jelly_analysis_node.tracking.calibration import CalibrationError
from jelly_sim_node import params
from jelly_sim_node.apps.options import add_quiet
from jelly_sim_node.apps.tracking_source import add_tracking_args, load_tank_tracks
from jelly_sim_node.io.output_files import OVERWRITE_HELP, check_outputs
from jelly_sim_node.twin.fit.tank import FitError


def register_cli(sub) -> None:
    p = sub.add_parser("fit", help="fit the twin of a tank to its tracked animals",
                       description=__doc__)
    p.add_argument("tracks", help="tracking file or folder (anything the bridge reads)")
    add_tracking_args(p)
    p.add_argument("--base", metavar="CONFIG",
                   help="the config to start from and keep what the data do not identify "
                        "(default: the embedded grid-1 defaults)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a key of the base config (repeatable)")
    p.add_argument("--collective", action="store_true",
                   help="also infer the tracer coupling (eps_phi0, s_phi2) by ABC-SMC")
    p.add_argument("--infer", action="append", metavar="KEY=LO:HI",
                   help="a further key for --collective with its prior range (repeatable)")
    p.add_argument("--scheduler", metavar="ADDR",
                   help="dask scheduler for the collective simulations (default: a local "
                        "cluster)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="local dask workers (default 2)")
    p.add_argument("--population", type=int, metavar="N", help="ABC-SMC population size")
    p.add_argument("--generations", type=int, metavar="N", help="ABC-SMC generations at most")
    p.add_argument("--bootstrap", type=int, default=20, metavar="N",
                   help="bootstrap replicates of the heading fit (default 20)")
    p.add_argument("--quality-runs", type=int, default=1, metavar="N",
                   help="twin runs per config for the fit quality (default 1; 0: none)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the bootstraps and twin runs")
    p.add_argument("--out", required=True, metavar="FIT.yaml", help="the fitted config")
    p.add_argument("--report", metavar="REPORT.nc", help="the estimates and diagnostics")
    p.add_argument("--png", metavar="REPORT.png", help="the fit quality as overlaid curves")
    p.add_argument("--overwrite", "--force", dest="overwrite", action="store_true",
                   help=OVERWRITE_HELP + " (--force: the same)")
    add_quiet(p, "no progress messages")
    p.set_defaults(func=cmd_fit)


def cmd_fit(args) -> int:
    from jelly_sim_node.twin.fit.fit_file import write_fit_config
    from jelly_sim_node.twin.fit.pipeline import fit_tracks
    from jelly_sim_node.twin.fit.report import write_report

    log = (lambda message: None) if args.quiet else (
        lambda message: print(f"fit: {message}", file=sys.stderr))
    try:
        check_outputs({"--out": args.out, "--report": args.report, "--png": args.png},
                      {"tracks": args.tracks, "--calibration": args.calibration,
                       "--base": args.base}, overwrite=args.overwrite)
        base = params.load_config(args.base, params.parse_set(args.set or []))
        priors = None
        if args.collective or args.infer:
            from jelly_sim_node.twin.fit.collective import (
                DEFAULT_PRIORS,
                parse_infer,
                prior_ranges,
            )

            priors = prior_ranges({**DEFAULT_PRIORS, **parse_infer(args.infer or [])}, base)
        elif args.scheduler:
            raise FitError("--scheduler runs the collective simulations: add --collective")
        if args.png and args.quality_runs <= 0:
            raise FitError("--png shows the fit quality: it needs --quality-runs >= 1")
        options = {k: v for k, v in (("scheduler", args.scheduler), ("workers", args.workers),
                                     ("population_size", args.population),
                                     ("generations", args.generations)) if v is not None}
        tracks, size = load_tank_tracks(args.tracks, args)
        fit = fit_tracks(tracks, size, base, collective=priors, collective_options=options,
                         quality=args.quality_runs > 0, quality_runs=max(args.quality_runs, 1),
                         n_bootstrap=args.bootstrap, seed=args.seed, log=log)
    except (FitError, CalibrationError, params.ConfigError, ValueError, OSError) as err:
        print(f"jelly-sim fit: {err}", file=sys.stderr)
        return 2
    command = shlex.join(["jelly-sim", *sys.argv[1:]])
    for path in (args.out, args.report, args.png):
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_fit_config(fit, Path(args.out), command)
    if args.report:
        write_report(fit, Path(args.report), command)
    if args.png:
        from jelly_analysis_node.figures.fit_quality import fit_quality_figure

        fit_quality_figure(fit.quality.to_dataset(), Path(args.png),
                           title=f"twin of {Path(fit.source).name}")
    if not args.quiet:
        print(summary(fit))
    return 0


def summary(fit) -> str:
    """The estimates as a table, for the terminal."""
    lines = [f"fitted {fit.source} in {fit.wall_time:.0f} s"]
    for r in fit.rows:
        status = r.interval_text() if r.identified else f"not identified ({r.reason})"
        lines.append(f"  {(r.symbol or r.name):>14} = {r.value:<10.4g} {r.unit:<10} {status}")
    if fit.quality is not None:
        from jelly_sim_node.twin.fit.quality import distance_table

        lines += ["fit quality (distance to the observed tracks; 0 = identical):",
                  distance_table(fit.quality)]
    lines += [f"note: {note}" for note in fit.notes]
    return "\n".join(lines)
