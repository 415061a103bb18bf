"""``jelly-sim transition``: where a sweep's per-run measure changes regime along one of its
axes, with a bootstrap interval over the runs (:mod:`jelly_analysis_node.statistics.transition`),
one line per value of the other axes."""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from jelly_analysis_node.statistics.transition import BOOTSTRAP_SAMPLES, LEVEL, locate
from jelly_sim_node.io.output_files import OVERWRITE_HELP, check_outputs, staged


class TransitionError(ValueError):
    """A results file or an option the command cannot use; the message names it."""


def transitions(results: Path, metric: str, over: str, level: float = LEVEL,
                samples: int = BOOTSTRAP_SAMPLES, log_axis: bool = False) -> list[dict]:
    """One entry per combination of the other axes: the crossing of ``metric`` along
    ``over``, with its interval and the ensemble means."""
    try:
        ds = xr.open_dataset(results)
    except (OSError, ValueError) as err:
        raise TransitionError(f"{results}: not a readable results file ({err})") from None
    with ds:
        if metric not in ds:
            per_run = sorted(v for v in ds.data_vars
                             if ds[v].dims[-1:] == ("run",) and over in ds[v].dims)
            raise TransitionError(f"{results}: no variable {metric!r}; per-run measures along "
                                  f"{over!r}: {', '.join(per_run) or 'none'}")
        values = ds[metric]
        if over not in values.dims or "run" not in values.dims:
            raise TransitionError(f"{metric} has dims {values.dims}: it needs {over!r} and "
                                  f"'run' (axes of this sweep: {ds.attrs.get('axes', ', '.join(map(str, ds.dims)))})")
        if "done" in ds:
            values = values.where(ds["done"] > 0)
        others = [d for d in values.dims if d not in (over, "run")]
        out = []
        for combo in itertools.product(*(values[d].values for d in others)):
            where = dict(zip(others, combo))
            cut = values.sel(where).transpose(over, "run")
            if not np.isfinite(cut.values).any():  # a sweep still running: not reached yet
                named = ", ".join(f"{k}={_plain(v):g}" for k, v in where.items())
                print(f"jelly-sim transition: {named}: no finished run yet, left out",
                      file=sys.stderr)
                continue
            reached = np.isfinite(cut.values).any(axis=1)
            if not reached.all():  # a sweep still running: its last points not yet
                named = ", ".join(f"{v:g}" for v in cut[over].values[~reached])
                print(f"jelly-sim transition: {over} = {named}: no finished run yet, left out",
                      file=sys.stderr)
                cut = cut[reached]
            x = cut[over].values.astype(float)
            try:
                found = locate(x, cut.values, level=level, samples=samples,
                               log_axis=log_axis)
            except ValueError as err:
                at = f" at {where}" if where else ""
                raise TransitionError(f"{metric}{at}: {err}") from None
            out.append({**{k: _plain(v) for k, v in where.items()}, "metric": metric,
                        "over": over, "level": level, "log_axis": log_axis,
                        "at": found.at, "low": found.low, "high": found.high,
                        "resolved": found.resolved,
                        "first_value": found.first_value, "last_value": found.last_value,
                        over + "_values": x.tolist(), "means": found.means.tolist(),
                        "spreads": found.spreads.tolist(),
                        "runs": int(np.isfinite(cut.values).sum(axis=1).min())})
    return out


def _plain(value):
    return value.item() if hasattr(value, "item") else value


def table(rows: list[dict]) -> str:
    """The crossings as a markdown table."""
    if not rows:
        return ""
    others = [k for k in rows[0] if k not in _FIELDS and not k.endswith("_values")]
    head = [*others, f"{rows[0]['over']} at crossing", "95 % interval", "first", "last", "runs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        interval = f"{r['low']:.4g}-{r['high']:.4g}" if r["resolved"] else "not resolved"
        lines.append("| " + " | ".join([*(f"{r[k]:g}" if isinstance(r[k], float) else str(r[k])
                                          for k in others),
                                        f"{r['at']:.4g}", interval, f"{r['first_value']:.3g}",
                                        f"{r['last_value']:.3g}", str(r["runs"])]) + " |")
    return "\n".join(lines)


_FIELDS = {"metric", "over", "level", "log_axis", "at", "low", "high", "resolved", "first_value",
           "last_value", "means", "spreads", "runs"}


def cmd_transition(args: argparse.Namespace) -> int:
    if not 0.0 < args.level < 1.0:
        print(f"jelly-sim transition: --level {args.level:g}: expected a fraction in (0, 1)",
              file=sys.stderr)
        return 2
    out = check_outputs({"--json": args.json}, {"results": args.results},
                        overwrite=args.overwrite).get("--json")
    try:
        rows = transitions(Path(args.results), args.metric, args.over, args.level,
                           log_axis=args.log_axis)
    except TransitionError as err:
        print(f"jelly-sim transition: {err}", file=sys.stderr)
        return 2
    print(table(rows))
    if out is not None:
        with staged({"--json": out}) as part:
            part["--json"].write_text(json.dumps(rows, indent=1) + "\n")
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser(
        "transition", help="locate a regime change along a sweep axis, with an interval",
        description="Where the ensemble mean of a per-run measure crosses half way between "
        "its values at the two ends of a sweep axis (e.g. R_min_run along gamma: clustered "
        "to uniform), with a bootstrap interval over the runs; one line per value of the "
        "other axes.")
    p.add_argument("results", metavar="RESULTS.nc", help="a sweep's results.nc")
    p.add_argument("--metric", default="R_min_run",
                   help="per-run variable (default: R_min_run)")
    p.add_argument("--over", required=True, metavar="AXIS",
                   help="the sweep axis to locate the change along (e.g. gamma)")
    p.add_argument("--level", type=float, default=LEVEL,
                   help=f"fraction of the way from the first to the last value (default {LEVEL})")
    p.add_argument("--log-axis", action="store_true",
                   help="interpolate between the points in log of the axis (scans spaced by "
                        "factors)")
    p.add_argument("--json", metavar="OUT.json", help="also write the crossings as JSON")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=cmd_transition)
