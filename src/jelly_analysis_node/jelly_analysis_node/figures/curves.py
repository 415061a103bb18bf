"""Panels of numbers against the swept parameter or time: the summary (N-bar, R_min,
Hex_max, Phi_max), the clustering times, the tracer transients and the time series of
every point.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from jelly_analysis_node.figures.analysis import (
    critical_gamma,
    fluid_area,
    runs_std,
    tracer_rate,
)
from jelly_analysis_node.figures.canvas import new_figure, suptitle
from jelly_analysis_node.figures.results import (
    Drawing,
    FigureError,
    axes_of,
    axis_label,
    fmt_value,
    label_of,
    numeric_axes,
    point_config,
    point_iter,
    sweep_title,
    window_text,
)


def _line_colours(n: int):
    """One colour per line: black and three tab colours up to four lines, else viridis."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"] if n > 4 else None
    base = ["k", "tab:blue", "tab:red", "tab:green"]
    return [cmap(k / max(1, n - 1) * 0.9) if cmap else base[k] for k in range(n)]


def _set_x(ax, ds, x: str, h: dict[str, Any]) -> None:
    ax.set_xlabel(axis_label(x))
    if h.get("xscale") == "log":
        ax.set_xscale("log")
        values = ds[x].values.astype(float)
        ax.set_xticks(values)
        ax.set_xticklabels([f"{v:g}" for v in values])
        ax.minorticks_off()


def _x_and_series(ds, h: dict[str, Any]) -> tuple[str, list[str]]:
    nums = numeric_axes(ds)
    x = h.get("x") or (nums[-1] if nums else None)
    if x is None:
        raise FigureError("summary: the sweep has no numeric axis to plot against")
    if x not in axes_of(ds):
        raise FigureError(f"figures.x = {x}: not an axis of the sweep ({', '.join(axes_of(ds))})")
    series = [a for a in axes_of(ds) if a != x]
    if h.get("series"):
        if h["series"] not in series:
            raise FigureError(f"figures.series = {h['series']}: not another axis of the sweep")
        series = [h["series"]] + [a for a in series if a != h["series"]]
    return x, series


def _mark_gamma_crit(ax, ds, h) -> None:
    if not h.get("gamma_crit"):
        return
    first = next(point_iter(ds, axes_of(ds)))[1]
    crit = critical_gamma(point_config(first), fluid_area(ds))
    ax.axvline(crit, color="k", ls="--", lw=1,
               label=f"Gamma_crit = J/S_phi2 = {crit:.2g} 1/s")


def fig_summary(drawing: Drawing) -> list[Path]:
    """Figs. 6e-f / 9e-f (one numeric axis) and 7c-d (with a series axis: one line each).

    The paper draws R_min, Hex_max and Phi_max on one panel with two y axes; here they get a
    panel each (with the Voronoi variants beside), which stays readable with several lines."""
    ds, h = drawing.ds, drawing.hints
    x, series = _x_and_series(ds, h)
    xs = ds[x].values.astype(float)
    lines = list(point_iter(ds, series))
    colors = _line_colours(len(lines))
    multi = len(lines) > 1
    fig = new_figure(12, 8)
    (ax_n, ax_r), (ax_h, ax_p) = fig.subplots(2, 2)
    window = np.atleast_1d(ds.attrs.get("csd_window", [np.nan, np.nan]))

    def errs(sub, name):
        return [runs_std(v) for v in np.atleast_2d(sub[name].values)]

    for (coords, sub), color in zip(lines, colors):
        tag = f" ({label_of(coords)})" if multi else ""
        mean = sub["mean_cluster_size_window"].values
        sigma = sub["mean_cluster_size_window_std"].values
        ax_n.errorbar(xs, mean, yerr=errs(sub, "mean_cluster_size_window_run"), fmt="o-",
                      color=color, capsize=3, label=f"N-bar{tag}")
        if not multi:
            ax_n.plot(xs, mean + sigma, "o", mfc="none", color="0.5",
                      label="N-bar + sigma-bar (spread over frames and runs)")
            ax_n.plot(xs, sub["cluster_size_p95_window"].values, "^--", color="tab:red",
                      label="95th percentile of rho_c")
        c_r = color if multi else "k"
        ax_r.errorbar(xs, sub["R_min"].values, yerr=errs(sub, "R_min_run"), fmt="o-",
                      color=c_r, capsize=3, label=f"R_min (6 nearest){tag}")
        if "R_voronoi_max" in sub and np.isfinite(sub["R_voronoi_max"].values).any():
            ax_r.errorbar(xs, sub["R_voronoi_max"].values, yerr=errs(sub, "R_voronoi_max_run"),
                          fmt="o:", mfc="none", color=color if multi else "tab:orange",
                          capsize=2, label=f"R_max (Voronoi){tag}")
        ax_h.errorbar(xs, sub["hex_max"].values, yerr=errs(sub, "hex_max_run"), fmt="s-",
                      color=color if multi else "tab:red", capsize=3,
                      label=f"Hex_max (24 nearest){tag}")
        if "hex_voronoi_max" in sub and np.isfinite(sub["hex_voronoi_max"].values).any():
            ax_h.errorbar(xs, sub["hex_voronoi_max"].values,
                          yerr=errs(sub, "hex_voronoi_max_run"), fmt="s:", mfc="none",
                          color=color if multi else "tab:orange", capsize=2,
                          label=f"Hex_max (Voronoi){tag}")
        ax_p.errorbar(xs, sub["tracer_ratio_max"].values, yerr=errs(sub, "tracer_ratio_max_run"),
                      fmt="^-", color=color if multi else "tab:green", capsize=3,
                      label=f"Phi_max{tag}")
    for which, style in (("onset", "--"), ("end", "-.")):
        name = f"mean_cluster_size_window_{which}"
        if name in ds and np.isfinite(ds[name].values).any():
            level = float(np.nanmean(ds[name].values))
            ax_n.axhline(level, color="0.3", ls=style, lw=0.9,
                         label=f"N-bar over {window_text(ds, which)} ({which}), all points")
    ax_n.set_ylabel("mean cluster size N-bar (agents)")
    ax_n.set_title(f"(e) cluster size over {window[0]:g}-{window[-1]:g} s, "
                   f"R_c = {float(ds.attrs.get('cluster_radius', np.nan)):g} m")
    ax_r.set_ylabel("R / R(t=0)")
    ax_r.set_title("(f) most clustered: R_min; Voronoi R_max")
    ax_h.set_ylabel("Hex / Hex(t=0)")
    ax_h.set_title("(f) hexagonal order Hex_max")
    ax_p.set_ylabel("Phi_max = max of phi_J / phi_tank")
    ax_p.set_title("(f) tracer ratio Phi_max")
    for ax in (ax_n, ax_r, ax_h, ax_p):
        _set_x(ax, ds, x, h)
        _mark_gamma_crit(ax, ds, h)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2 if len(lines) > 4 else 1)
    suptitle(fig, f"{sweep_title(ds)}\nmarkers: extremes of the smoothed ensemble mean, window "
                 f"means; error bars: spread (sd) of the per-run values", fontsize=9)
    return drawing.save(fig, "summary")


def fig_transients(drawing: Drawing) -> list[Path]:
    """Fig. 7a: phi_J and phi_tank against time, the J slope, tau_sat and the tau*_R range."""
    ds, h = drawing.ds, drawing.hints
    spec = h.get("transients") or {}
    sub_all = drawing.select(spec.get("select"))
    free = [a for a in axes_of(sub_all) if a in sub_all.dims]
    lines = list(point_iter(sub_all, free))
    colors = _line_colours(len(lines))
    t = ds["time"].values
    fig = new_figure(11, 4.5)
    ax, ax_r = fig.subplots(1, 2)
    taus = []
    for (coords, sub), color in zip(lines, colors):
        ax.plot(t, sub["phi_tank_smooth"].values, color=color, lw=1.4,
                label=label_of(coords) or "phi_tank")
        ax.plot(t, sub["phi_agents_smooth"].values, color=color, lw=1.1, ls="--")
        ax_r.plot(t, sub["R_smooth"].values, color=color, lw=1.2, label=label_of(coords))
        tau = float(sub["tau_R"].values)
        if math.isfinite(tau):
            taus.append(tau)
    first = lines[0][1]
    j = tracer_rate(point_config(first), fluid_area(ds))
    values = np.concatenate([s["phi_agents_smooth"].values.ravel() for _, s in lines])
    top = max(float(np.nanmax(values)) if np.isfinite(values).any() else 0.0, 1e-9)
    t_line = t[t * j <= 1.05 * top]
    ax.plot(t_line, j * t_line, color="limegreen", lw=2.5, alpha=0.8,
            label=f"J t, J = {j:.2g} 1/s (analytic)")
    if 1 / j <= t[-1]:
        ax.axvline(1 / j, color="k", ls="--", lw=1, label=f"tau_sat = 1/J = {1 / j:.0f} s")
    for k, tau in enumerate((min(taus), max(taus)) if taus else ()):
        for a in (ax, ax_r):
            a.axvline(tau, color="tab:red", lw=1, ls="-",
                      label="range of tau*_R" if (k == 0 and a is ax) else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tracer: phi_tank (solid), phi_J at the agents (dashed)")
    ax.set_title("(a) tracer transients")
    ax.legend(fontsize=7, loc="upper left")
    ax_r.set_xlabel("time [s]")
    ax_r.set_ylabel("R / R(t=0), smoothed ensemble mean")
    ax_r.set_title("R transients (tau*_R = time of R_min)")
    for a in (ax, ax_r):
        a.grid(alpha=0.3)
    fixed = ", ".join(fmt_value(k, v) for k, v in (spec.get("select") or {}).items())
    suptitle(fig, f"{sweep_title(ds)}" + (f"; {fixed}" if fixed else ""), fontsize=9)
    return drawing.save(fig, "transients")


def fig_times(drawing: Drawing) -> list[Path]:
    """Fig. 7b: tau*_R (solid, dots) and tau*_Phi (dashed, squares) against the parameter."""
    ds, h = drawing.ds, drawing.hints
    x, series = _x_and_series(ds, h)
    xs = ds[x].values.astype(float)
    lines = list(point_iter(ds, series))
    colors = _line_colours(len(lines))
    fig = new_figure(6.5, 4.5)
    ax = fig.subplots()
    for (coords, sub), color in zip(lines, colors):
        tag = f" ({label_of(coords)})" if coords else ""
        ax.errorbar(xs, sub["tau_R"].values,
                    yerr=[runs_std(v) for v in sub["tau_R_run"].values], fmt="o-", lw=2,
                    color=color, capsize=3, label=f"tau*_R{tag}")
        ax.errorbar(xs, sub["tau_tracer_ratio"].values,
                    yerr=[runs_std(v) for v in sub["tau_tracer_ratio_run"].values],
                    fmt="s--", mfc="none", color=color, capsize=2, label=f"tau*_Phi{tag}")
    _set_x(ax, ds, x, h)
    ax.set_ylabel("time of the extreme [s]")
    ax.set_title("(b) clustering time tau*_R and time of Phi_max tau*_Phi")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    suptitle(fig, sweep_title(ds), fontsize=9)
    return drawing.save(fig, "times")


def fig_timeseries(drawing: Drawing) -> list[Path]:
    """Overview: R, Hex, Phi and mean cluster size against time, every point."""
    ds = drawing.ds
    free = [a for a in axes_of(ds) if a in ds.dims]
    points = list(point_iter(ds, free))
    colors = _line_colours(len(points))
    t = ds["time"].values
    fig = new_figure(12, 7)
    axes = fig.subplots(2, 2, sharex=True)
    quantities = (("R_smooth", "R / R(t=0)", "R (6 nearest)"),
                  ("hex_smooth", "Hex / Hex(t=0)", "Hex (24 nearest)"),
                  ("tracer_ratio_smooth", "Phi = phi_J / phi_tank", "tracer ratio"),
                  ("mean_cluster_size_smooth", "mean cluster size (agents)", "cluster size"))
    for ax, (name, ylabel, title) in zip(axes.flat, quantities):
        for (coords, sub), color in zip(points, colors):
            mean = sub[name].values
            ax.plot(t, mean, color=color, lw=1.2, label=label_of(coords) or "ensemble")
            spread = sub[f"{name}_std"].values
            if np.isfinite(spread).any():
                ax.fill_between(t, mean - spread, mean + spread, color=color, alpha=0.12, lw=0)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    ncol = 1 if len(points) <= 8 else 2
    axes[0, 0].legend(fontsize=6, ncol=ncol)
    suptitle(fig, f"{sweep_title(ds)}: smoothed ensemble means, bands = spread between runs",
                 fontsize=9)
    return drawing.save(fig, "timeseries")
