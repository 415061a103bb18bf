"""The cluster-size distribution panels of Fig. 4: rho_c(K, t) over time and the windowed
CSDs on log axes with their maximum-likelihood log-normal fit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jelly_analysis_node.figures.analysis import csd_time_edges
from jelly_analysis_node.figures.canvas import new_figure, suptitle
from jelly_analysis_node.figures.results import (
    Drawing,
    FigureError,
    figure3_point,
    point_config,
    sweep_title,
    window_text,
    windows,
)
from jelly_analysis_node.statistics.size_distribution import (
    PAPER_LOGNORMAL,
    fit_lognormal,
    lognormal_pmf,
)


def _integer_log_axis(axis) -> None:
    """Ticks at 1, 2, 3, 5, 10, ... agents on a log axis of cluster sizes."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, ScalarFormatter

    lo, hi = axis.get_view_interval()
    ticks = [v for v in (1, 2, 3, 5, 10, 20, 30, 50, 100, 200, 300, 500, 1000, 2000, 5000)
             if lo * 0.99 <= v <= hi * 1.01]
    axis.set_major_locator(FixedLocator(ticks))
    axis.set_major_formatter(ScalarFormatter())
    axis.set_minor_locator(NullLocator())
    axis.set_minor_formatter(NullFormatter())


#: Window colours as in the paper's Fig. 4 (onset green, clustering red; end blue as in 4c).
WINDOW_COLOURS = {"onset": "tab:green", "clustering": "tab:red", "end": "tab:blue"}


def fig_csd_time(drawing: Drawing) -> list[Path]:
    """Fig. 4b: rho_c(K, t) (``csd_over_time``: per-cluster fractions averaged over the frames
    of each time bin and the runs) on a log K axis and log colours; dashed lines: the
    averaging windows of ``csd`` (Fig. 4c)."""
    from matplotlib.colors import LogNorm

    ds, h = drawing.ds, drawing.hints
    if "csd_over_time" not in ds:
        raise FigureError("csd_time: no csd_over_time in the results (written since the "
                          "time-binned CSD; re-gather with `jelly-sim sweep --aggregate-only`)")
    sub, label = figure3_point(ds, h, "csd_time", drawing.notes)
    rho = np.asarray(sub["csd_over_time"].values, dtype=float)
    rho = np.ma.masked_invalid(np.where(rho > 0, rho, np.nan))
    if not rho.count():
        raise FigureError(f"csd_time: no clusters at {label or 'the point'}")
    largest = int(np.nonzero(rho.count(axis=0))[0].max()) + 1
    edges_k = np.arange(0.5, largest + 1.0)
    edges_t = csd_time_edges(sub["csd_time"])
    fig = new_figure(8, 4.8)
    ax = fig.subplots()
    mesh = ax.pcolormesh(edges_t, edges_k, rho[:, :largest].T, norm=LogNorm(),
                         cmap="magma_r", shading="flat")
    fig.colorbar(mesh, ax=ax, label="rho_c(K): fraction of clusters, mean of the runs (log)")
    ax.set_yscale("log")
    ax.set_ylim(0.5, largest + 0.5)
    _integer_log_axis(ax.yaxis)
    for name, (t0, t1) in sorted(windows(ds).items(), key=lambda item: item[1]):
        for k, edge in enumerate((t0, t1)):
            ax.axvline(edge, color=WINDOW_COLOURS.get(name, "0.4"), ls="--", lw=1.2,
                       label=f"{name} window {t0:g}-{t1:g} s" if k == 0 else None)
    ax.set_xlim(edges_t[0], edges_t[-1])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("cluster size K (agents)")
    width = float(sub["csd_time"].attrs.get("bin_width", np.nan))
    ax.set_title(f"(b) CSD over time in {width:g} s bins, R_c = "
                 f"{float(ds.attrs.get('cluster_radius', np.nan)):g} m", fontsize=10)
    fig.legend(fontsize=8, loc="outside lower center", ncol=3,
               title="dashed: averaging windows of the CSDs (Fig. 4c)", title_fontsize=8)
    suptitle(fig, f"{sweep_title(ds)}; {label}", fontsize=9)
    return drawing.save(fig, "csd_time")


def fig_csd(drawing: Drawing) -> list[Path]:
    """Fig. 4c: the CSD in each window on log axes with the maximum-likelihood discrete
    log-normal (per cluster, K = 1..N) of the clustering window and the paper's."""
    ds, h = drawing.ds, drawing.hints
    sub, label = figure3_point(ds, h, "csd", drawing.notes)
    sizes = sub["cluster_size"].values
    k_max = max(int(point_config(sub)["agents"]["n"]), sizes.size)  # the largest cluster: N
    fig = new_figure(7.5, 4.8)
    ax = fig.subplots()
    window = np.atleast_1d(ds.attrs.get("csd_window", [np.nan, np.nan]))
    curves = [("onset", "csd_onset", "k"), ("clustering", "csd", "tab:red"),
              ("end", "csd_end", "tab:blue")]
    for name, var, color in curves:
        if var not in sub:
            continue
        rho = sub[var].values
        keep = np.isfinite(rho) & (rho > 0)
        if not keep.any():
            continue
        text = (f"{window[0]:g}-{window[-1]:g} s" if var == "csd"
                else window_text(ds, var.removeprefix("csd_")))
        mean_name = ("mean_cluster_size_window" if var == "csd"
                     else f"mean_cluster_size_window_{var.removeprefix('csd_')}")
        ax.plot(sizes[keep], rho[keep], "o-", color=color, ms=4, lw=1,
                label=f"rho_c(K), {text}")
        if mean_name in sub:
            ax.axvline(float(sub[mean_name].values), color=color, lw=0.9,
                       ls="-." if var == "csd" else "--",
                       label=f"N-bar = {float(sub[mean_name].values):.3g} ({text})")
        if var == "csd":
            fit = fit_lognormal(np.where(keep, rho, 0.0), k_max)
            kk = sizes[: max(2, int(keep.nonzero()[0].max()) + 1)]
            at = kk.astype(int) - 1
            ax.plot(kk, lognormal_pmf(fit.mu, fit.sigma, k_max)[at], color="limegreen",
                    lw=3, alpha=0.7, label=f"maximum-likelihood log-normal: ln K mean "
                                           f"{fit.mu:.2f}, sd {fit.sigma:.2f}")
            ax.plot(kk, lognormal_pmf(*PAPER_LOGNORMAL, k_max)[at], color="darkgreen",
                    lw=1, ls=":", label="paper: ln K mean 0.3, sd 0.45")
    ax.set_xscale("log")
    ax.set_yscale("log")
    lowest = [np.nanmin(np.where(sub[v].values > 0, sub[v].values, np.nan))
              for _, v, _ in curves if v in sub and (sub[v].values > 0).any()]
    if lowest:  # the reference curves must not squash the data
        ax.set_ylim(bottom=min(lowest) / 5)
    _integer_log_axis(ax.xaxis)
    ax.set_xlabel("cluster size K (agents)")
    ax.set_ylabel("rho_c(K): fraction of clusters")
    ax.set_title(f"(c) cluster-size distributions, R_c = "
                 f"{float(ds.attrs.get('cluster_radius', np.nan)):g} m")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    suptitle(fig, f"{sweep_title(ds)}; {label}", fontsize=9)
    return drawing.save(fig, "csd")
