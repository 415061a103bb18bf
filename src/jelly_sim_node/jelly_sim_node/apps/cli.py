"""`jelly-sim`: batch runs, flows, analysis and the demo, from the command line."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from jelly_sim_node import params
from jelly_sim_node.apps import (
    analysis_commands,
    csd_fit_command,
    fit_command,
    flow_command,
    inflow_command,
    sweep,
    tracking_commands,
    transition_command,
)
from jelly_sim_node.apps.interrupts import interrupts_held_while_compiling
from jelly_sim_node.apps.options import add_quiet
from jelly_sim_node.apps.run import run_to_file
from jelly_sim_node.io.output_files import (
    OVERWRITE_HELP,
    OutputError,
    check_outputs,
    describe_os_error,
    partial_path,
    staged,
)


def config_from_args(args) -> params.Config:
    overrides = params.parse_set(args.set or [])
    cfg = params.load_config(args.config, overrides)
    if getattr(args, "duration", None) is not None:
        cfg = cfg.updated({"run.duration": args.duration})
    if getattr(args, "seed", None) is not None:
        cfg = cfg.updated({"run.seed": args.seed})
    return cfg


def config_inputs(args, cfg: params.Config) -> dict:
    """The files a config-driven command reads: the config and its flow file."""
    return {"config": args.config,
            "flow.file": cfg.flow.file if cfg.flow.kind == "file" else None}


def cmd_run(args) -> int:
    cfg = config_from_args(args)
    outputs = check_outputs({"--out": args.out, "--png": args.png, "--rrd": args.rrd},
                            config_inputs(args, cfg), overwrite=args.overwrite)
    partial = partial_path(outputs["--out"])
    t0 = time.perf_counter()
    try:
        with staged({"out": outputs["--out"], "png": outputs.get("--png"),
                     "rrd": outputs.get("--rrd")}, keep_partial=True) as part:
            run_to_file(cfg, part["out"], part["png"], progress=not args.quiet,
                        command=shlex.join(sys.argv), rrd=part["rrd"])
    except (KeyboardInterrupt, OSError) as err:
        why = ("interrupted" if isinstance(err, KeyboardInterrupt)
               else describe_os_error(err))
        kept = (f"{partial} keeps the frames written so far ({args.out} untouched)"
                if partial.exists() else "nothing written")
        print(f"jelly-sim run: {why}; {kept}", file=sys.stderr)
        return 130 if isinstance(err, KeyboardInterrupt) else 1
    if not args.quiet:
        print(f"wrote {args.out} ({cfg.run.duration:g} s simulated in "
              f"{time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_config(args) -> int:
    cfg = config_from_args(args)
    if args.yaml:
        print(params.to_yaml(cfg), end="")
        return 0
    table = params.parameter_table()
    for key, value in cfg.flat().items():
        meta = table[key]
        unit = f" [{meta['unit']}]" if meta["unit"] and meta["unit"] != "1" else ""
        bounds = params.range_text(key)
        bounds = f"    ({bounds})" if bounds != key.split(".")[1] else ""
        print(f"{key} = {value}{unit}{bounds}    # {meta['doc']}")
    return 0


def cmd_demo(args) -> int:
    """The grid-1 quiescent scenario on the embedded defaults: run file, picture, summary."""
    import numpy as np
    import xarray as xr

    out = Path(args.out)
    cfg = params.Config().updated({"run.duration": args.duration})
    check_outputs({"--out": out}, folders=["--out"])  # the demo's own files are replaced
    run_file, png = out / "grid1_quiescent.nc", out / "grid1_quiescent.png"
    t0 = time.perf_counter()
    with staged({"run": run_file, "png": png}) as part:
        run_to_file(cfg, part["run"], part["png"], progress=True, command=shlex.join(sys.argv))
    wall = time.perf_counter() - t0
    with xr.open_dataset(run_file) as ds:
        x, y = ds["x"].values[-1], ds["y"].values[-1]
        nn = _mean_nearest_neighbour(np.column_stack([x, y]))
        print(f"demo: N = {cfg.agents.n}, {cfg.run.duration:g} s simulated in {wall:.1f} s")
        print(f"  tank mean tracer at the end: {float(ds['tracer_mean'][-1]):.4f}")
        print(f"  mean nearest-neighbour distance: {nn:.3f} m")
        print(f"  wrote {run_file} and {png}")
    return 0


def _mean_nearest_neighbour(points):
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(points).query(points, k=2)
    return float(dist[:, 1].mean())


def version() -> str:
    """The installed distribution's version."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("jelly-twin")
    except PackageNotFoundError:
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jelly-sim", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    def add_config_args(p, config_required=False):
        p.add_argument("config", nargs=None if config_required else "?", default=None,
                       help="YAML config (default: the embedded grid-1 defaults)")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a parameter by dotted key or leaf name (repeatable)")

    p = sub.add_parser(
        "run", help="run a simulation to a NetCDF file",
        description="Run the model of a config (default: the embedded grid-1 defaults) and "
                    "write the agents, tracer and flow frames to a run file every "
                    "output.interval; `jelly-sim analyze` measures it. An interrupted run "
                    "keeps its frames in OUT.partial.nc.")
    add_config_args(p)
    p.add_argument("--duration", type=float, metavar="S",
                   help="simulated time [s] (default: run.duration of the config)")
    p.add_argument("--seed", type=int, metavar="N", help="random seed (default: run.seed)")
    p.add_argument("--out", required=True, metavar="RUN.nc", help="output NetCDF file")
    p.add_argument("--png", metavar="RUN.png", help="also write a picture of the final swarm")
    p.add_argument("--rrd", metavar="RUN.rrd",
                   help="also write a rerun recording (view it with `rerun RUN.rrd`)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    add_quiet(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "config", help="print the resolved parameters with units and ranges",
        description="Print every key of a config (default: the embedded grid-1 defaults) "
                    "after --set, with its unit, allowed range and meaning; with --yaml as "
                    "a config file that `jelly-sim run` reads back.")
    add_config_args(p)
    p.add_argument("--yaml", action="store_true",
                   help="print a YAML config file (save it and edit it) instead of the list")
    p.set_defaults(func=cmd_config)

    p = sub.add_parser(
        "demo", help="grid-1 quiescent demo: run file, PNG and summary",
        description="Run the paper's grid-1 quiescent scenario on the embedded defaults "
                    "and write its run file and picture to DIR (replacing the demo's own "
                    "files there), with a short summary. `jelly-twin-demo` is the ROS twin.")
    p.add_argument("--out", default="demo_output", metavar="DIR",
                   help="output folder (default: demo_output)")
    p.add_argument("--duration", type=float, default=180.0, metavar="S",
                   help="simulated time [s] (default 180)")
    p.set_defaults(func=cmd_demo)

    flow_command.register_cli(sub)
    sweep.register_cli(sub)
    analysis_commands.register_cli(sub)
    fit_command.register_cli(sub)
    tracking_commands.register_cli(sub)
    transition_command.register_cli(sub)
    csd_fit_command.register_cli(sub)
    inflow_command.register_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with interrupts_held_while_compiling():
            return args.func(args)
    except params.ConfigError as err:
        print(f"jelly-sim: {err}", file=sys.stderr)
        return 2
    except OutputError as err:
        print(f"jelly-sim {args.command}: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of the output left (`jelly-sim config | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as err:  # writing an output failed: a full disk, a folder gone
        print(f"jelly-sim {args.command}: {describe_os_error(err)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("jelly-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
