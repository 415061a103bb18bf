"""``jelly-sim inflow``: where the swarm sits in the inflow tank (experiment 3), in numbers
with their spread over runs: the fractions of agents near the outlet, near the inlet, in
the quiescent upper-right quarter and in the lower-right one, and the distance of each persistent cluster's centre from
the turning shock (library: ``jelly_analysis_node.inflow``).

Inputs are run files (one ensemble, "runs given") or sweep folders, whose sweep.json lists
the run file of every task: one ensemble per point, by its label (``behaviour=all``);
tasks whose run file is not (or no longer) there are left out, and said so.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from jelly_analysis_node import inflow
from jelly_analysis_node.run_files import RunFileError
from jelly_sim_node.apps.sweep.tasks import format_value
from jelly_sim_node.io.output_files import OVERWRITE_HELP, check_outputs, staged

GIVEN = "runs given"


def ensembles(inputs: list[str]) -> tuple[dict[str, list[Path]], list[str]]:
    """{ensemble label: run files} from run files and sweep folders, and notes on tasks
    without a run file."""
    groups: dict[str, list[Path]] = {}
    notes = []
    for text in inputs:
        path = Path(text)
        if not path.is_dir():
            groups.setdefault(GIVEN, []).append(path)
            continue
        table = path / "sweep.json"
        try:
            tasks = json.loads(table.read_text())["tasks"]
            listed = [(t["params"], t["run_file"]) for t in tasks]
        except FileNotFoundError:
            raise inflow.InflowError(f"{path}: a folder without sweep.json (not a sweep "
                                     f"folder)") from None
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise inflow.InflowError(f"{table}: not a readable sweep table ({err})") from None
        missing = 0
        for params, run_file in listed:
            label = ", ".join(f"{k}={format_value(v)}" for k, v in params.items()) or "base"
            if len(inputs) > 1:
                label = f"{path.name}: {label}"
            if (path / run_file).exists():
                groups.setdefault(label, []).append(path / run_file)
            else:
                missing += 1
        if missing:
            notes.append(f"{path}: {missing} of {len(listed)} task(s) have no run file "
                         f"(not run yet, or run_files: drop); left out")
        if missing == len(listed):
            raise inflow.InflowError(f"{path}: none of its {len(listed)} task(s) has a run "
                                     f"file")
    return groups, notes


def _fraction(entry: dict[str, Any]) -> str:
    mean, sd = entry["mean"], entry["sd"]
    if mean is None:
        return "-"
    return f"{mean:.3f}" + (f" ± {sd:.3f}" if sd is not None else "")


def _distance(entry: dict[str, Any]) -> str:
    if entry["median"] is None:
        return f"- ({entry['clusters']} clusters, no shock)" if entry["clusters"] else "-"
    return (f"{entry['median']:.1f} [{entry['min']:.1f}, {entry['max']:.1f}] "
            f"(n = {entry['with_shock']})")


def markdown_tables(summaries: dict[str, dict[str, Any]],
                    runs: dict[str, list[inflow.RunPlaces]], near: float) -> str:
    """The ensembles (mean ± sd over runs; distances: median [range] over every cluster of
    every run) and then every run."""
    head = ["ensemble", "runs", f"near outlet (<= {near:g} m)", f"near inlet (<= {near:g} m)",
            "upper-right quarter", "lower-right quarter", "clusters per run",
            "cluster to shock [m]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, s in summaries.items():
        lines.append("| " + " | ".join([
            label, str(s["runs"]), *(_fraction(s[k]) for k in inflow.FRACTIONS),
            " ".join(str(n) for n in s["clusters_per_run"]),
            _distance(s["shock_distance"])]) + " |")
    head = ["ensemble", "run file", "frames", "near outlet", "near inlet",
            "upper-right quarter", "lower-right quarter",
            "clusters: centre (x, y) [m], share, to shock [m]"]
    lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, group in runs.items():
        for r in group:
            clusters = "; ".join(
                f"({c.x:.1f}, {c.y:.1f}) {c.share:.2f} "
                + ("-" if c.shock_distance != c.shock_distance else f"{c.shock_distance:.1f}")
                for c in r.clusters) or "none"
            lines.append("| " + " | ".join([
                label, r.source, f"{r.frames} ({r.first_time:g}-{r.last_time:g} s)",
                *("-" if getattr(r, k) != getattr(r, k) else f"{getattr(r, k):.3f}"
                  for k in inflow.FRACTIONS), clusters]) + " |")
    return "\n".join(lines)


def cmd_inflow(args: argparse.Namespace) -> int:
    """``jelly-sim inflow``: run files or sweep folders -> tables (and JSON). Exit code."""
    out = check_outputs({"--json": args.json}, {f"input {k}": p for k, p in
                                                 enumerate(args.runs)},
                        overwrite=args.overwrite).get("--json")
    options = {"window": tuple(args.window), "near": args.near,
               "density_factor": args.density_factor, "separation": args.separation,
               "shock_time": args.shock_time, "stride": args.stride}
    try:
        groups, notes = ensembles(args.runs)
        runs = {label: [inflow.measure_file(p, **options) for p in paths]
                for label, paths in groups.items()}
    except (inflow.InflowError, RunFileError) as err:
        lines = str(err).splitlines()  # netCDF and xarray messages run on with advice
        print(f"jelly-sim inflow: {lines[0] if lines else type(err).__name__}",
              file=sys.stderr)
        return 2
    summaries = {label: inflow.summarise(group) for label, group in runs.items()}
    print(markdown_tables(summaries, runs, args.near))
    for note in notes + [f"{r.source}: {n}" for g in runs.values() for r in g
                         for n in r.notes]:
        print(f"note: {note}", file=sys.stderr)
    if out is not None:
        report = {"inputs": args.runs, "options": options, "definitions": _DEFINITIONS,
                  "notes": notes,
                  "ensembles": {label: {**summaries[label],
                                        "run_files": [r.as_dict() for r in runs[label]]}
                                for label in runs}}
        with staged({"json": out}) as part:
            part["json"].write_text(json.dumps(report, indent=1))
        print(f"wrote {out}", file=sys.stderr)
    return 0


_DEFINITIONS = {
    "near_outlet, near_inlet": "fraction of agents within NEAR of an outlet (inlet): the "
                               "inner faces of the wall cells it opens",
    "quiet_quarter": "fraction of agents with x > L/2 and y > L/2",
    "lower_right_quarter": "fraction of agents with x > L/2 and y < L/2",
    "clusters": "peaks of the window's mean density above DENSITY_FACTOR x N / A_fluid, "
                "3 x 3 maxima at least SEPARATION apart; centre: density-weighted centroid "
                "of the cells nearest the peak; share: fraction of the agents in them",
    "shock_distance": "distance of a cluster's centre from the nearest turning-shock line "
                      "(|U| = S_U2 where U . grad|U| > 0) of the window's mean flow or of "
                      "the frame at --shock-time",
    "sd": "sample standard deviation over the runs (ddof = 1)",
}


def register_cli(subparsers) -> None:
    """Add ``inflow`` to an argparse subparsers object (sets ``func``)."""
    p = subparsers.add_parser(
        "inflow", help="occupancy of the inflow tank's places over runs -> table",
        description="Measure run files of the inflow tank (experiment 3) over a time "
                    "window: the fraction of agents near the outlets, near the inlets, in "
                    "the upper-right and in the lower-right quarter, and each persistent "
                    "cluster's distance from the turning shock; print markdown tables of "
                    "every ensemble (mean ± sd over its runs) and every run.")
    p.add_argument("runs", nargs="+", metavar="RUN",
                   help="run files (one ensemble) or sweep folders (one ensemble per point)")
    p.add_argument("--window", nargs=2, type=float, default=list(inflow.WINDOW),
                   metavar=("S", "S"),
                   help="time window [s] (default %(default)s)")
    p.add_argument("--near", type=float, default=inflow.NEAR, metavar="M",
                   help="distance [m] from an opening that counts as near it (default 5)")
    p.add_argument("--density-factor", type=float, default=inflow.DENSITY_FACTOR,
                   metavar="X", help="a persistent cluster's peak density in units of the "
                                     "tank's mean density N / A_fluid (default 5)")
    p.add_argument("--separation", type=float, default=inflow.SEPARATION, metavar="M",
                   help="peaks closer than this [m] are one cluster (default 5)")
    p.add_argument("--shock-time", type=float, metavar="S",
                   help="the turning shock of the flow frame nearest this time [s] (the "
                        "paper's Fig. 10b: 4800) instead of the window's mean flow")
    p.add_argument("--stride", type=int, default=1, metavar="N",
                   help="use every N-th frame of the window (default 1)")
    p.add_argument("--json", metavar="OUT.json", help="also write every number as JSON")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=cmd_inflow)
