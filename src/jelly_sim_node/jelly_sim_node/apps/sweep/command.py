"""``jelly-sim sweep SWEEP.yaml --out DIR``: parameter sweeps on dask.distributed.

The command line of a sweep: its arguments, the ``sweep`` subcommand of ``jelly-sim`` and
the stand-alone entry ``python -m jelly_sim_node.apps.sweep``. Exit codes: 0 ok, 1 some task
failed, 2 a sweep file or output folder that cannot be used, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jelly_sim_node.apps.options import add_quiet
from jelly_sim_node.apps.sweep.aggregate import aggregate
from jelly_sim_node.apps.sweep.cluster import run_sweep
from jelly_sim_node.apps.sweep.plan import load_sweep
from jelly_sim_node.apps.sweep.spec import SweepError
from jelly_sim_node.apps.sweep.tasks import task_status
from jelly_sim_node.io.output_files import OutputError, check_outputs


def cmd_sweep(args: argparse.Namespace) -> int:
    """``jelly-sim sweep``; returns the exit code (0 ok, 1 some task failed, 2 bad input)."""
    try:
        sweep = load_sweep(args.sweep, quick=args.quick, runs=args.runs, duration=args.duration,
                           run_files=args.run_files)
    except SweepError as err:
        print(f"jelly-sim sweep: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:  # a resumable folder: its run files are the sweep's own, replaced only when complete
        check_outputs({"--out": out}, {"sweep file": args.sweep}, folders=["--out"])
    except OutputError as err:
        print(f"jelly-sim sweep: {err}", file=sys.stderr)
        return 2
    if args.dry_run:
        print(sweep.summary())
        for t in sweep.tasks(out):
            print(f"  p{t.point:03d} run {t.run:2d} seed {t.seed:20d}  {t.label}  "
                  f"[{task_status(t)}]")
        return 0
    try:
        if args.aggregate_only:
            aggregate(sweep, out, lambda line: print(line, file=sys.stderr),
                      point_files=args.point_metrics)
            return 0
        report = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers,
                           progress=not args.quiet, point_files=args.point_metrics)
    except SweepError as err:
        print(f"jelly-sim sweep: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"{sweep.name}: {len(report.completed)} task(s) run, {report.skipped} skipped, "
          f"{len(report.failed)} failed in {report.wall_s:.1f} s"
          + (f"; results in {report.results}" if report.results else ""))
    return 0 if report.ok else 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", metavar="SWEEP.yaml", help="sweep file (see sweeps/)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (resumable)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing dask scheduler (default: a LocalCluster on "
                        "127.0.0.1)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster workers, one thread each (default: the CPU count)")
    p.add_argument("--quick", action="store_true",
                   help="the sweep file's quick variant (fewer runs, shorter)")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="override runs per point")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="override the simulated time per run [s]")
    p.add_argument("--run-files", choices=("keep", "drop"), default=None,
                   help="keep each run file, or delete it once analysed (default: the sweep "
                        "file's run_files)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the tasks with their seeds and status, run nothing")
    p.add_argument("--aggregate-only", action="store_true",
                   help="rebuild results.nc from the finished tasks, run nothing")
    p.add_argument("--point-metrics", action="store_true",
                   help="also write each point's ensemble DIR/runs/<point>/metrics.nc "
                        "(`jelly-sim plot` reads it)")
    add_quiet(p)


def register_cli(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to an argparse subparsers object (sets ``func``)."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep on dask (resumable) -> DIR/results.nc",
        description="Run every (point, run) of a sweep file as a dask task, write each run "
                    "and metrics file as it finishes, and gather DIR/results.nc.")
    add_arguments(p)
    p.set_defaults(func=cmd_sweep)
    return p


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m jelly_sim_node.apps.sweep SWEEP.yaml --out DIR``."""
    parser = argparse.ArgumentParser(prog="jelly-sim sweep", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return cmd_sweep(parser.parse_args(argv))
