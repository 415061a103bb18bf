"""``jelly-sim flow CONFIG [--set key=value ...] [--duration S] [--interval S] --out FLOW.nc``

Computes the Navier-Stokes flow of a config alone, for inspection and for caching: the solver
spins up ``flow.spinup`` seconds from rest, then records ``--duration`` more seconds (default 0:
only the spun-up state). Frames are written at agent time 0 (the spun-up state) and then

- without ``--interval``: every agent snapshot of the solver (`providers.snapshot_steps`),
  so a run with ``flow.kind=file`` replays exactly the flow ``flow.kind=navier_stokes`` would
  compute on the fly;
- with ``--interval S``: every S seconds (and at the end).

Reuse the file in runs with ``--set flow.kind=file --set flow.file=FLOW.nc`` (one frame: a
steady flow; several: replayed, the last one held; see `providers.FileFlow`).

Examples::

    jelly-sim flow config/cavity_re100.yaml --out cavity_re100.nc
    jelly-sim flow config/grid2_flow.yaml --duration 7200 --out grid2_flow.nc
    jelly-sim flow config/grid2_flow.yaml --set flow.spinup=4800 --out spun_up.nc
"""

from __future__ import annotations

import argparse
import sys
import time as wallclock

import numpy as np

from jelly_sim_node import params
from jelly_sim_node.apps.options import add_quiet
from jelly_sim_node.io.output_files import (
    OVERWRITE_HELP,
    OutputError,
    check_outputs,
    describe_os_error,
    staged,
)
from jelly_sim_node.physics.grid import Grid


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="YAML config (flow.kind must be navier_stokes)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a config value (repeatable)")
    parser.add_argument("--duration", type=float, default=0.0, metavar="S",
                        help="flow time to record after the spin-up [s] (default 0: only the "
                             "spun-up state)")
    parser.add_argument("--interval", type=float, default=None, metavar="S",
                        help="time between written frames [s] (default: every agent snapshot "
                             "of the solver, for exact replay)")
    parser.add_argument("--out", required=True, metavar="FLOW.nc", help="output NetCDF file")
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    add_quiet(parser)


def register_cli(subparsers) -> argparse.ArgumentParser:
    """Add the ``flow`` subcommand to an argparse ``subparsers`` object."""
    parser = subparsers.add_parser(
        "flow", help="compute the Navier-Stokes tank flow alone and write it to NetCDF",
        description=__doc__.split("\n", 1)[1].replace("``", "`").strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    parser.set_defaults(func=run)
    return parser


def _reynolds(cfg: params.Config, grid: Grid) -> str:
    f = cfg.flow
    if f.lid_speed:
        edge = (grid.cells - 2) * grid.dx
        return f"cavity Re = rho lid_speed L / mu = {f.rho * f.lid_speed * edge / f.mu:.4g} " \
               f"(L = {edge:.4g} m, the fluid edge)"
    return f"tank Re = rho inflow_speed size / mu = {f.rho * f.inflow_speed * grid.size / f.mu:.4g}"


def run(args: argparse.Namespace) -> int:
    """Run the ``flow`` subcommand; returns the exit code."""
    from tqdm import tqdm

    from jelly_sim_node.flow.flow_file import FlowWriter
    from jelly_sim_node.flow.navier_stokes import NavierStokes
    from jelly_sim_node.flow.providers import SolverFlow

    try:
        cfg = params.load_config(args.config, params.parse_set(args.overrides))
        out = check_outputs({"--out": args.out}, {"config": args.config},
                            overwrite=args.overwrite)["--out"]
    except (params.ConfigError, OutputError, OSError) as exc:
        print(f"jelly-sim flow: {exc}", file=sys.stderr)
        return 2
    if cfg.flow.kind != "navier_stokes":
        print(f"jelly-sim flow: flow.kind is '{cfg.flow.kind}'; this command solves "
              "flow.kind = navier_stokes (add --set flow.kind=navier_stokes)", file=sys.stderr)
        return 2
    if args.duration < 0 or (args.interval is not None and args.interval <= 0):
        print("jelly-sim flow: --duration must be >= 0 and --interval > 0", file=sys.stderr)
        return 2

    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    spinup, duration = cfg.flow.spinup, args.duration
    print(f"flow: {grid.cells}x{grid.cells} cells, dx = {grid.dx:.4g} m, dt = {solver.dt:.4g} s, "
          f"{_reynolds(cfg, grid)}; spin-up {spinup:g} s, record {duration:g} s -> {args.out}")

    started = wallclock.perf_counter()
    bar = tqdm(total=round(spinup + duration, 6), unit="s", unit_scale=False,
               disable=args.quiet, desc="flow", leave=False,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")

    def progress(s: NavierStokes) -> None:
        bar.update(min(s.time, bar.total) - bar.n)

    flow = SolverFlow(solver, spinup, progress)
    eps = 1e-9 * max(1.0, duration)
    try:
        with staged({"out": out}) as part, FlowWriter(
                part["out"], cfg, grid, spinup=solver.time, pressure=True,
                solver_dt=solver.dt) as writer:
            writer.append(flow.first, solver.pressure)
            if args.interval is None:
                last = flow.first
                while last.time < duration - eps:
                    last = flow.next_snapshot()
                    writer.append(last, solver.pressure)
            else:
                targets = [k * args.interval
                           for k in range(1, int(duration / args.interval) + 1)]
                targets = [t for t in targets if t < duration - eps]
                if duration > eps:
                    targets.append(duration)
                for target in targets:
                    solver.advance(flow.time_offset + target, progress)
                    writer.append(solver.snapshot(flow.time_offset), solver.pressure)
            frames = writer.frames
    except OSError as err:
        print(f"jelly-sim flow: {describe_os_error(err)}; {out} untouched", file=sys.stderr)
        return 1
    finally:
        bar.close()
    div = np.abs(solver.divergence()).max()
    print(f"wrote {frames} frame(s) to {args.out}: solver time {solver.time:.6g} s, "
          f"{solver.steps} steps (dt = {solver.dt:.4g} s), {wallclock.perf_counter() - started:.1f}"
          f" s wall; max |div U| = {div:.2e} 1/s; inflow {solver.inflow_rate:.4g}, outflow "
          f"{solver.outflow_rate():.4g} m^2/s")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point: ``python -m jelly_sim_node.apps.flow_command CONFIG ...``."""
    parser = argparse.ArgumentParser(prog="jelly-sim flow", description=__doc__.split("\n\n")[1])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
