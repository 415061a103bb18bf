"""Pictures of the tank: swarm snapshots over the tracer, the clusters of one snapshot,
the flow with its decision regions and turning shock, and the time-averaged densities.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from jelly_analysis_node.figures.analysis import (
    abs_vorticity,
    capped_flow,
    recruitment_region,
)
from jelly_analysis_node.figures.canvas import new_figure, suptitle
from jelly_analysis_node.figures.results import (
    Drawing,
    FigureError,
    axes_of,
    figure3_selection,
    label_of,
    point_config,
    point_iter,
    snapshot_of,
    sweep_title,
)
from jelly_analysis_node.inflow import turning_shock
from jelly_analysis_node.statistics import cluster_labels
from jelly_analysis_node.viz.palette import (
    CLUSTER_COLOURS,
    SOLITARY_GREY,
    as_floats,
    cluster_colours,
    in_clusters,
)


def _draw_swarm(ax, sub, k_snap: int, cfg: dict[str, Any], *, run: int = 0,
                quiver_every: int = 3, colorbar: bool = True, fig=None, vmax=None):
    size = cfg["tank"]["size"]
    solid = np.asarray(sub["solid"].values).astype(bool)
    tracer = np.asarray(sub["snap_tracer"].values[run, k_snap], dtype=float)
    extent = (0, size, 0, size)
    shown = np.ma.masked_where(solid, tracer)
    vmax = vmax or max(float(shown.max()) if shown.count() else 0.0, 1e-3)
    im = ax.imshow(shown, origin="lower", extent=extent, cmap="Blues", vmin=0, vmax=vmax,
                   interpolation="nearest")
    walls = np.ma.masked_where(~solid, np.ones_like(tracer))
    ax.imshow(walls, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.3,
              interpolation="nearest")
    on = recruitment_region(tracer, solid, cfg)
    if on.any():  # small green squares at the cell centres, the tracer stays visible
        xc, yc = np.meshgrid(sub["x_centre"].values, sub["y_centre"].values)
        ax.scatter(xc[on], yc[on], marker="s", s=2.0, c="limegreen", lw=0, alpha=0.75)
    if "snap_u" in sub:
        u = np.asarray(sub["snap_u"].values[run, k_snap], dtype=float)
        v = np.asarray(sub["snap_v"].values[run, k_snap], dtype=float)
        if np.nanmax(np.hypot(u, v)) > 1e-6:
            xc, yc = np.meshgrid(sub["x_centre"].values, sub["y_centre"].values)
            s = slice(1, None, quiver_every)
            uq, vq, cap = capped_flow(u, v, solid)
            dx = size / solid.shape[1]
            ax.quiver(xc[s, s], yc[s, s], uq[s, s], vq[s, s], color="tab:orange", width=0.006,
                      alpha=0.9, angles="xy", scale_units="xy",
                      scale=cap / (0.9 * quiver_every * dx))
    x = sub["snap_x"].values[run, k_snap]
    y = sub["snap_y"].values[run, k_snap]
    ax.scatter(x, y, s=4 if x.size > 500 else 7, c="k", edgecolors="white", linewidths=0.25)
    ax.set_xlim(0, size)
    ax.set_ylim(0, size)
    ax.set_aspect("equal")
    if colorbar and fig is not None:
        fig.colorbar(im, ax=ax, shrink=0.8, pad=0.01).ax.tick_params(labelsize=6)
    return im


def fig_snapshots(drawing: Drawing) -> list[Path]:
    """Swarm snapshots over the tracer (Figs. 6a-d, 8, 9a-d, 11, 12a-f)."""
    ds, h = drawing.ds, drawing.hints
    spec = h.get("snapshots") or {}
    sub_all = drawing.select(spec.get("select"))
    labels = [str(s) for s in ds["snapshot"].values]
    show = [str(s) for s in spec.get("show", [])] or (
        ["tau_R"] if "tau_R" in labels and len(labels) <= 2 else labels)
    missing = [s for s in show if s not in labels]
    show = [s for s in show if s in labels]
    if missing:
        drawing.notes.append(f"snapshots {', '.join(missing)} not kept"
                             + ("" if show else f"; drawing the kept ones ({', '.join(labels)})"))
    show = show or labels
    free = [a for a in axes_of(sub_all) if a in sub_all.dims]
    rows_axis = spec.get("rows")
    if rows_axis and rows_axis in free:
        free = [rows_axis] + [a for a in free if a != rows_axis]
    points = list(point_iter(sub_all, free))
    n_rows, n_cols = (len(points), len(show))
    if n_cols == 1 and n_rows > 1:  # one snapshot per point: lay the points out in a grid
        if len(free) == 2:
            n_rows, n_cols = sub_all.sizes[free[0]], sub_all.sizes[free[1]]
        else:  # one row up to 4 panels, 3 columns up to 9, else a near-square grid
            n = len(points)
            n_cols = n if n <= 4 else 3 if n <= 9 else math.ceil(math.sqrt(n))
            n_rows = math.ceil(len(points) / n_cols)
    width = min(3.1 * n_cols + 0.6, 22)
    fig = new_figure(width, width / n_cols * 0.92 * n_rows + 0.7)
    grid = np.atleast_2d(fig.subplots(n_rows, n_cols, squeeze=False))
    panel = 0
    for p, (coords, sub) in enumerate(points):
        cfg = point_config(sub)
        done = np.flatnonzero(np.asarray(sub["done"].values).ravel())
        for c, name in enumerate(show):
            ax = grid.flat[panel] if len(show) == 1 else grid[p, c]
            panel += 1
            letter = chr(ord("a") + (panel - 1) % 26)
            if done.size == 0:  # every run of this point failed
                ax.text(0.5, 0.5, "no finished run", ha="center", va="center",
                        transform=ax.transAxes, fontsize=8)
                ax.set_title(f"({letter}) {label_of(coords)}", fontsize=7)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            run = int(done[0])
            k = labels.index(name)
            _draw_swarm(ax, sub, k, cfg, fig=fig, run=run)
            t = float(sub["snapshot_time"].values[run, k])
            head = f"({letter}) t = {t:.0f} s" + (" (tau*_R)" if name == "tau_R" else "") + (
                f", run {run}" if run else "")
            ax.set_title(f"{head}\n{label_of(coords)}" if coords else head, fontsize=7)
            ax.tick_params(labelsize=6)
    for ax in list(grid.flat)[panel:]:
        ax.set_visible(False)
    suptitle(fig, f"{sweep_title(ds)}; each point's first finished run (run 0 unless said). Blue: "
                 f"tracer phi (per-panel scale); black dots: "
                 f"agents; light-green squares: recruitment region S_phi2 < phi < 1 - S_phi2 "
                 f"(eps_phi > 0); orange arrows: flow (the paper draws them green)", fontsize=8)
    return drawing.save(fig, "snapshots")


def fig_clusters(drawing: Drawing) -> list[Path]:
    """Fig. 4a: one snapshot's decomposition into clusters (links shorter than R_c), each
    cluster (K >= 2) in its own colour, solitary agents grey, over the tank."""
    from matplotlib.lines import Line2D

    ds, h = drawing.ds, drawing.hints
    selection = figure3_selection(h, "clusters")
    coords, sub, run, k = snapshot_of(ds, selection, (h.get("clusters") or {}).get("time"),
                                      "clusters", drawing.notes)
    cfg = point_config(sub)
    r_c = float(ds.attrs["cluster_radius"])
    x = np.asarray(sub["snap_x"].values[run, k], dtype=float)
    y = np.asarray(sub["snap_y"].values[run, k], dtype=float)
    labels, sizes = cluster_labels(np.column_stack([x, y]), r_c)
    colours = as_floats(cluster_colours(labels))
    member = in_clusters(labels)
    size = cfg["tank"]["size"]
    solid = np.asarray(sub["solid"].values).astype(bool)
    fig = new_figure(6.4, 6.2)
    ax = fig.subplots()
    ax.imshow(np.ma.masked_where(~solid, np.ones(solid.shape)), origin="lower",
              extent=(0, size, 0, size), cmap="Greys", vmin=0, vmax=1.3,
              interpolation="nearest")
    dot = 6 if x.size > 500 else 12
    ax.scatter(x[~member], y[~member], s=dot, c=colours[~member], lw=0)
    ax.scatter(x[member], y[member], s=dot * 1.6, lw=0.2, edgecolors="k", c=colours[member])
    ax.set_xlim(0, size)
    ax.set_ylim(0, size)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    n_clusters = int((sizes >= 2).sum())
    t = float(sub["snapshot_time"].values[run, k])
    ax.set_title(f"(a) clusters at t = {t:.0f} s, R_c = {r_c:g} m: {n_clusters} with K >= 2, "
                 f"largest K = {int(sizes.max()) if sizes.size else 0}", fontsize=9)
    fig.legend(handles=[
        Line2D([], [], ls="", marker="o", color=as_floats(CLUSTER_COLOURS[0]), mec="k",
               mew=0.3, label=f"cluster member ({int(member.sum())}), one colour per cluster "
                              f"(colours repeat after {len(CLUSTER_COLOURS)})"),
        Line2D([], [], ls="", marker="o", color=as_floats(SOLITARY_GREY),
               label=f"solitary agent, K = 1 ({int((~member).sum())})")],
        fontsize=8, loc="outside lower center", ncol=1)
    where = label_of({**(selection or {}), **coords})
    suptitle(fig, f"{sweep_title(ds)}; {where + ', ' if where else ''}run {run}", fontsize=8)
    return drawing.save(fig, "clusters")


def fig_flow(drawing: Drawing) -> list[Path]:
    """Fig. 10: |C| with the flow; decision regions |U| > S_U2 and |C| > S_C2 and the
    turning shock (green): the edge |U| = S_U2 where the flow enters the counter-current
    region, U . grad|U| > 0 (:func:`turning_shock`)."""
    from matplotlib.colors import LogNorm

    ds, h = drawing.ds, drawing.hints
    if "snap_u" not in ds or not np.nanmax(np.abs(ds["snap_u"].values)) > 0:
        raise FigureError("flow: the results hold no flow (U = 0 in every snapshot)")
    spec = h.get("flow") or {}
    coords, sub, run, k = snapshot_of(ds, spec.get("select"), spec.get("time"), "flow",
                                      drawing.notes)
    cfg = point_config(sub)
    times = sub["snapshot_time"].values[run]
    u = np.asarray(sub["snap_u"].values[run, k], dtype=float)
    v = np.asarray(sub["snap_v"].values[run, k], dtype=float)
    solid = np.asarray(sub["solid"].values).astype(bool)
    size = cfg["tank"]["size"]
    dx = size / solid.shape[1]
    c = abs_vorticity(u, v, solid, dx)
    speed = np.where(solid, np.nan, np.hypot(u, v))
    xc, yc = np.meshgrid(sub["x_centre"].values, sub["y_centre"].values)
    extent = (0, size, 0, size)
    fig = new_figure(12, 5.4)
    ax_a, ax_b = fig.subplots(1, 2)
    positive = np.where(c > 0, c, np.nan)
    lo = max(np.nanpercentile(positive, 2) if np.isfinite(positive).any() else 1e-5, 1e-6)
    hi = max(np.nanmax(positive) if np.isfinite(positive).any() else 1e-3, lo * 10)
    im = ax_a.imshow(np.ma.masked_invalid(positive), origin="lower", extent=extent,
                     cmap="magma_r", norm=LogNorm(lo, hi), interpolation="nearest")
    fig.colorbar(im, ax=ax_a, label="|C| [1/s]", shrink=0.85)
    s = slice(1, None, 2)
    uq, vq, cap = capped_flow(u, v, solid)
    ax_a.quiver(xc[s, s], yc[s, s], uq[s, s], vq[s, s], color="tab:green", width=0.0035,
                angles="xy", scale_units="xy", scale=cap / (2.4 * dx))
    ax_a.set_title(f"(a) flow U (arrows; longest = {cap:.2g} m/s or more)\nand |C|, "
                   f"t = {times[k]:.0f} s", fontsize=10)
    s_u2, s_c2 = cfg["counter_current"]["s_u2"], cfg["turbulence"]["s_c2"]
    im = ax_b.imshow(np.ma.masked_invalid(speed), origin="lower", extent=extent,
                     cmap="Greys", vmin=0, interpolation="nearest", alpha=0.6)
    fig.colorbar(im, ax=ax_b, label="|U| [m/s]", shrink=0.85)
    cc = speed > s_u2
    ta = c > s_c2
    ax_b.scatter(xc[cc], yc[cc], marker="^", s=14, facecolors="none", edgecolors="tab:blue",
                 lw=0.8, label=f"counter-current: |U| > S_U2 = {s_u2:g} m/s")
    ax_b.scatter(xc[ta], yc[ta], marker="s", s=22, facecolors="none", edgecolors="tab:red",
                 lw=0.8, label=f"turbulence avoidance: |C| > S_C2 = {s_c2:g} 1/s")
    shock = turning_shock(sub["x_centre"].values, sub["y_centre"].values, u, v, solid, s_u2)
    for n, line in enumerate(shock):
        ax_b.plot(line[:, 0], line[:, 1], color="green", lw=2.5, solid_capstyle="round",
                  label=None if n else "turning shock: |U| = S_U2 where U . grad|U| > 0\n"
                                       "(the flow enters the counter-current region)")
    if not shock:
        ax_b.plot([], [], color="green", lw=2.5, label="turning shock (|U| = S_U2 with "
                                                       "U . grad|U| > 0): none")
    ax_b.set_title("(b) decision regions\n", fontsize=10)
    ax_b.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14))  # off the tank
    walls = np.ma.masked_where(~solid, np.ones_like(u))
    for ax in (ax_a, ax_b):
        ax.imshow(walls, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.3,
                  interpolation="nearest")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
    where = label_of({**(spec.get("select") or {}), **coords})
    suptitle(fig, f"{sweep_title(ds)}; {where + ', ' if where else ''}run {run}; |C| from "
                  f"cell-centre velocities (central differences)", fontsize=9)
    return drawing.save(fig, "flow")


def fig_density(drawing: Drawing) -> list[Path]:
    """Fig. 12g-l: time-averaged densities rho-bar, one panel per point (log colours)."""
    from matplotlib.colors import LogNorm

    ds, h = drawing.ds, drawing.hints
    free = [a for a in axes_of(ds) if a in ds.dims]
    points = list(point_iter(drawing.select((h.get("density") or {}).get("select")), free))
    n_cols = min(len(points), 3 if len(points) in (3, 6, 9) else 4)
    n_rows = math.ceil(len(points) / n_cols)
    fig = new_figure(3.6 * n_cols + 1.0, 3.3 * n_rows + 0.6)
    grid = np.atleast_2d(fig.subplots(n_rows, n_cols, squeeze=False))
    maps = [np.asarray(sub["density"].values, dtype=float) for _, sub in points]
    positive = np.concatenate([m[np.isfinite(m) & (m > 0)] for m in maps] + [np.array([])])
    if positive.size == 0:
        raise FigureError("density: every density map is empty")
    lo, hi = np.percentile(positive, 5), positive.max()
    norm = LogNorm(max(lo, hi * 1e-4), hi)
    im = None
    for k, ((coords, sub), m) in enumerate(zip(points, maps)):
        ax = grid.flat[k]
        cfg = point_config(sub)
        size = cfg["tank"]["size"]
        solid = np.asarray(sub["solid"].values).astype(bool)
        shown = np.ma.masked_where(solid | ~(m > 0), m)
        im = ax.imshow(shown, origin="lower", extent=(0, size, 0, size), cmap="viridis",
                       norm=norm, interpolation="nearest")
        ax.imshow(np.ma.masked_where(~solid, np.ones_like(m)), origin="lower",
                  extent=(0, size, 0, size), cmap="Greys", vmin=0, vmax=1.3)
        ax.set_facecolor("0.93")
        ax.set_title(f"({chr(ord('g') + k) if len(points) == 6 else chr(ord('a') + k)}) "
                     f"{label_of(coords)}", fontsize=8)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
    for ax in list(grid.flat)[len(points):]:
        ax.set_visible(False)
    fig.colorbar(im, ax=grid.ravel().tolist(), label="rho-bar [agents / m^2] (log)",
                 shrink=0.8)
    window = ds.attrs.get("density_window", "all frames")
    suptitle(fig, f"{sweep_title(ds)}; time-averaged density over {window}, runs averaged; "
                 f"light grey: never visited", fontsize=8)
    return drawing.save(fig, "density")
