"""The paper's figure panels of sweep results as PNG (:func:`make_figures`, run by
``jelly-sim figures RESULTS [RESULTS ...] --out DIR``).

RESULTS is a sweep output folder (holding ``results.nc``) or a ``results.nc`` written by
``jelly-sim sweep``. What is drawn follows the sweep file's ``figures:`` block (stored in
results.nc) and, where it says nothing, the shape of the sweep:

========================  ==============================================================
panel (file suffix)       content (paper figure)
========================  ==============================================================
``summary``               mean cluster size N-bar with its spread sigma-bar and the 95th
                          percentile; R_min and R_max (Voronoi); Hex_max (nearest and
                          Voronoi); Phi_max; each against the swept parameter, error bars
                          the run-to-run spread (Figs. 6e-f, 9e-f; 7c-d with ``series``)
``transients``            phi_J (dashed) and phi_tank (solid) against time with the
                          analytic slope J, tau_sat = 1/J and the range of tau*_R (Fig. 7a)
``times``                 tau*_R and tau*_Phi against the swept parameter (Fig. 7b)
``clusters``              a swarm snapshot, each cluster (links < R_c) in its own colour,
                          solitary agents grey (Fig. 4a)
``csd_time``              rho_c(K, t), the run-averaged CSD in time bins, as a colour map
                          with the averaging windows dashed (Fig. 4b)
``csd``                   cluster-size distributions on log axes in the analysis windows
                          with a log-normal fit (Fig. 4c)
``snapshots``             swarm over the tracer, the recruitment region
                          S_phi2 < phi < 1 - S_phi2 marked, flow arrows where the flow
                          moves (Figs. 6a-d, 8, 9a-d, 11, 12a-f)
``flow``                  |C| with the flow, and the decision regions |U| > S_U2
                          (counter-current) and |C| > S_C2 (turbulence avoidance) with the
                          turning shock (``inflow.turning_shock``) (Fig. 10)
``density``               time-averaged density maps rho-bar (Fig. 12g-l)
``timeseries``            R, Hex, Phi and N against time for every point (overview)
========================  ==============================================================

Beside the PNG files, ``<sweep>_table.md`` lists every point's headline numbers (N-bar, K95,
R_min, tau*_R, Hex_max, the Voronoi extremes, Phi_max, tau*_Phi) with the run-to-run spread.

The ``figures:`` block (all optional)::

    figures:
      panels: [summary, snapshots, csd]   # which panels (default: by the sweep's shape)
      x: s_phi2                           # the abscissa axis of summary/times
      series: d_phi                       # one line per value of this axis
      xscale: log                         # linear | log
      gamma_crit: true                    # mark Gamma_crit = J / S_phi2 on the x axis
      transients: {select: {d_phi: 0.001}}
      csd: {select: {s_phi2: 0.01, d_phi: 0.001}}
      csd_time: {select: {...}}           # (default: the csd selection, one point for Fig. 4)
      clusters: {select: {...}, time: 100}  # the snapshot nearest 100 s (default: csd's)
      snapshots: {show: [tau_R], rows: d_phi, select: {...}}
      flow: {select: {behaviour: all}, time: 4800}

Everything is drawn from results.nc alone (no run files needed). The panels are drawn by
:mod:`.curves` (numbers against the parameter or time), :mod:`.distributions` (Fig. 4's CSDs)
and :mod:`.maps` (pictures of the tank), from :mod:`.results` with the numbers of
:mod:`.analysis`, on the figures of :mod:`.canvas`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jelly_analysis_node.figures.analysis import runs_std
from jelly_analysis_node.figures.curves import (
    fig_summary,
    fig_times,
    fig_timeseries,
    fig_transients,
)
from jelly_analysis_node.figures.distributions import fig_csd, fig_csd_time
from jelly_analysis_node.figures.maps import fig_clusters, fig_density, fig_flow, fig_snapshots
from jelly_analysis_node.figures.results import (
    Drawing,
    FigureError,
    axes_of,
    hints,
    numeric_axes,
    open_results,
    point_iter,
    sweep_title,
)

DPI = 130  # the panels' default resolution [dots per inch]
TABLE_COLUMNS = (  # (results variable, per-run variable for the spread, heading, format)
    ("mean_cluster_size_window", "mean_cluster_size_window_run", "N-bar (window)", ".3g"),
    ("cluster_size_p95_window", "cluster_size_p95_window_run", "K95 (window)", ".3g"),
    ("R_min", "R_min_run", "R_min", ".3f"),
    ("tau_R", "tau_R_run", "tau*_R [s]", ".0f"),
    ("hex_max", "hex_max_run", "Hex_max", ".3f"),
    ("R_voronoi_max", "R_voronoi_max_run", "R_max (Vor.)", ".3f"),
    ("hex_voronoi_max", "hex_voronoi_max_run", "Hex_max (Vor.)", ".3f"),
    ("tracer_ratio_max", "tracer_ratio_max_run", "Phi_max", ".3g"),
    ("tau_tracer_ratio", "tau_tracer_ratio_run", "tau*_Phi [s]", ".0f"),
)


def summary_table(ds) -> str:
    """The headline numbers of every point as a Markdown table: the value from the smoothed
    ensemble mean (extremes) or the window mean, +- the spread (sd) of the per-run values."""
    free = [a for a in axes_of(ds) if a in ds.dims]
    columns = [c for c in TABLE_COLUMNS if c[0] in ds and np.isfinite(ds[c[0]].values).any()]
    window = np.atleast_1d(ds.attrs.get("csd_window", [np.nan, np.nan]))
    head = (f"{sweep_title(ds)}; window {window[0]:g}-{window[-1]:g} s, R_c = "
            f"{float(ds.attrs.get('cluster_radius', np.nan)):g} m; R and Hex normalised by "
            f"their value near t = 0; +- sd of the per-run values")
    lines = [head, "",
             "| " + " | ".join(free + ["runs"] + [c[2] for c in columns]) + " |",
             "|" + "---|" * (len(free) + 1 + len(columns))]
    for coords, sub in point_iter(ds, free):
        cells = [f"{v:g}" if isinstance(v, float) else str(v) for v in coords.values()]
        cells.append(str(int(np.asarray(sub["done"].values).sum())))
        for name, per_run, _, form in columns:
            value = float(sub[name].values)
            spread = runs_std(sub[per_run].values) if per_run in sub else np.nan
            text = "n/a" if not math.isfinite(value) else format(value, form)
            if math.isfinite(spread) and math.isfinite(value):
                text += f" +- {format(spread, form)}"
            cells.append(text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


DRAW = {"summary": fig_summary, "transients": fig_transients, "times": fig_times,
        "clusters": fig_clusters, "csd_time": fig_csd_time, "csd": fig_csd,
        "snapshots": fig_snapshots, "flow": fig_flow, "density": fig_density,
        "timeseries": fig_timeseries}

PANELS = tuple(DRAW)  # the panel names, in the order of the table above


def default_panels(ds) -> list[str]:
    """The panels a sweep gets when its file names none: by its shape."""
    panels = ["snapshots", "timeseries", "csd_time", "csd"]
    if numeric_axes(ds):
        panels.insert(0, "summary")
    if "snap_u" in ds and np.nanmax(np.abs(ds["snap_u"].values)) > 0:
        panels += ["flow", "density"]
    return panels


def make_figures(results: str | Path, out: str | Path, panels: Sequence[str] | None = None,
                 log=None, dpi: int = DPI) -> list[Path]:
    """Draw the panels of one results file into ``out`` at ``dpi``; returns the PNG paths.

    Also writes ``<sweep>_table.md``, the headline numbers of every point
    (:func:`summary_table`).

    A panel that cannot be drawn from these results is reported through ``log`` and skipped
    (an explicitly requested panel raises :class:`FigureError`)."""
    log = log or (lambda line: None)
    ds = open_results(results)
    h = hints(ds)
    chosen = list(panels or h.get("panels") or default_panels(ds))
    unknown = [p for p in chosen if p not in DRAW]
    if unknown:
        raise FigureError(f"unknown panel(s) {', '.join(unknown)} (known: {', '.join(PANELS)})")
    stem = str(ds.attrs.get("sweep", "sweep")) + ("_quick" if int(ds.attrs.get("quick", 0))
                                                   else "")
    written: list[Path] = []
    table = Path(out) / f"{stem}_table.md"
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text(summary_table(ds))
    log(f"wrote {table}")
    for name in chosen:
        drawing = Drawing(ds, h, Path(out), stem, dpi)
        try:
            written += DRAW[name](drawing)
        except FigureError as err:
            if panels:
                raise
            log(f"{stem}: skipped {name}: {err}")
        for note in drawing.notes:
            log(f"{stem} {name}: {note}")
    return written
