"""Pictures of a metrics file (`jelly-sim plot`): the smoothed series with their spread, the
cluster-size distribution and the density map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from jelly_analysis_node import timeseries as ts
from jelly_analysis_node.figures.analysis import csd_time_edges
from jelly_analysis_node.figures.canvas import new_figure, save_figure
from jelly_analysis_node.run_files import RunFileError
from jelly_analysis_node.statistics import M_NEAREST

PLOT_DPI = 110  # resolution of the plot_metrics panels [dots per inch]


def plot_metrics(metrics: xr.Dataset | str | Path, out_dir: str | Path | None = None,
                 dpi: float = PLOT_DPI) -> list[Path]:
    """Draw the paper-style panels of a metrics dataset to PNG files.

    ``<stem>_timeseries.png``: R and Hex (normalised, nearest and Voronoi), the tracer ratio
    Phi with phi_J and phi_tank, and the cluster sizes, each the smoothed ensemble mean with
    the spread between runs and the extremes marked; ``<stem>_csd.png``: the windowed CSD on
    log axes and the CSD over time; ``<stem>_density.png``: the time-averaged density map.
    Returns the paths written (into ``out_dir``, default the metrics file's folder) at
    ``dpi``."""
    from matplotlib.colors import LogNorm

    if isinstance(metrics, (str, Path)):
        stem_path = Path(metrics)
        with xr.open_dataset(stem_path, decode_times=False) as opened:
            ds = opened.load()
    else:
        stem_path = Path("metrics.nc")
        ds = metrics
    missing = [v for v in ("R_smooth", "hex_smooth", "csd", "density", "time")
               if v not in ds.variables]
    if missing:
        raise RunFileError(f"{stem_path}: not a metrics file, lacks {', '.join(missing)}")
    out_dir = Path(out_dir) if out_dir is not None else stem_path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    t = ds["time"].values
    title = (f"{int(ds.attrs.get('n_runs', 1))} run(s), R_c = "
             f"{float(ds.attrs.get('cluster_radius', np.nan)):g} m")
    written = []

    def band(ax, name, label, color):
        mean = ds[f"{name}_smooth"].values
        spread = ds[f"{name}_smooth_std"].values
        ax.plot(t, mean, color=color, label=label)
        if np.isfinite(spread).any():
            ax.fill_between(t, mean - spread, mean + spread, color=color, alpha=0.2, lw=0)

    def mark(ax, value_name, time_name, color, label):
        value, at = float(ds[value_name]), float(ds[time_name])
        if np.isfinite(value):
            ax.axvline(at, color=color, ls="--", lw=0.8)
            ax.plot([at], [value], "o", color=color,
                    label=f"{label} = {value:.3g} at {at:.4g} s")

    fig = new_figure(11, 7.5)
    axes = fig.subplots(2, 2, sharex=True)
    ax = axes[0, 0]
    band(ax, "R", "R (6 nearest)", "k")
    band(ax, "R_voronoi", "R (Voronoi)", "tab:orange")
    mark(ax, "R_min", "tau_R", "tab:red", "R_min")
    ax.set_ylabel("R / R(t=0)")
    ax.set_title("(a) local mean-square distance")
    ax = axes[0, 1]
    band(ax, "hex", f"Hex ({int(ds.attrs.get('m_nearest', M_NEAREST))} nearest)", "tab:red")
    band(ax, "hex_voronoi", "Hex (Voronoi)", "tab:orange")
    mark(ax, "hex_max", "tau_hex", "k", "Hex_max")
    ax.set_ylabel("Hex / Hex(t=0)")
    ax.set_title("(b) hexagonal order")
    ax = axes[1, 0]
    if np.isfinite(ds["tracer_ratio_smooth"].values).any():
        band(ax, "tracer_ratio", "Phi", "tab:green")
        mark(ax, "tracer_ratio_max", "tau_tracer_ratio", "tab:green", "Phi_max")
        twin = ax.twinx()
        twin.plot(t, ds["phi_agents_smooth"].values, color="tab:blue", lw=0.8,
                  label="phi_J (agents)")
        twin.plot(t, ds["phi_tank_smooth"].values, color="tab:gray", lw=0.8,
                  label="phi_tank")
        twin.set_ylabel("tracer phi")
        twin.legend(loc="lower right", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no tracer in the run files", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_ylabel("Phi = phi_J / phi_tank")
    ax.set_title("(c) tracer ratio")
    ax = axes[1, 1]
    band(ax, "mean_cluster_size", "per cluster", "k")
    band(ax, "mean_cluster_size_per_agent", "per agent", "tab:blue")
    band(ax, "cluster_size_p95", "95th percentile", "tab:red")
    window = np.atleast_1d(ds.attrs.get("csd_window", ts.CSD_WINDOW))
    ax.axvspan(float(window[0]), float(window[-1]), color="tab:red", alpha=0.08,
               label="CSD window")
    ax.set_ylabel("cluster size K")
    ax.set_title("(d) cluster size")
    for ax in axes.flat:
        if ax.get_legend_handles_labels()[0]:  # the tracer panel of tracks has none
            ax.legend(loc="upper left" if ax is axes[1, 0] else "best", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Swarm statistics, smoothed ensemble mean +- spread ({title})")
    written.append(save_figure(fig, out_dir / f"{stem_path.stem}_timeseries.png", dpi))

    fig = new_figure(11, 4.5)
    ax_csd, ax_time = fig.subplots(1, 2)
    sizes = ds["cluster_size"].values
    for k in range(ds.sizes["run"]):
        runs_csd = ds["csd_run"].values[k]
        keep = runs_csd > 0
        ax_csd.plot(sizes[keep], runs_csd[keep], color="0.7", lw=0.7)
    csd = ds["csd"].values
    keep = csd > 0
    ax_csd.plot(sizes[keep], csd[keep], "ko-", ms=3, label="ensemble")
    for name, style in (("mean_cluster_size_window", "--"),
                        ("mean_cluster_size_per_agent_window", "-.")):
        value = float(ds[name])
        if np.isfinite(value):
            ax_csd.axvline(value, color="tab:red", ls=style,
                           label=f"{name.replace('_window', '')} = {value:.3g}")
    if keep.any():
        ax_csd.set_xscale("log")
        ax_csd.set_yscale("log")
    ax_csd.set_xlabel("cluster size K")
    ax_csd.set_ylabel("rho_c(K)")
    ax_csd.set_title(f"(a) CSD over {float(window[0]):g}-{float(window[-1]):g} s")
    ax_csd.legend(fontsize=8)
    binned = np.ma.masked_invalid(np.where(ds["csd_over_time"].values > 0,
                                           ds["csd_over_time"].values, np.nan))
    if binned.count() and sizes.size:
        edges_k = np.concatenate([sizes - 0.5, [sizes[-1] + 0.5]])
        mesh = ax_time.pcolormesh(csd_time_edges(ds["csd_time"]), edges_k, binned.T,
                                  norm=LogNorm())
        fig.colorbar(mesh, ax=ax_time, label="rho_c(K)")
        ax_time.set_yscale("log")
    for edge in window:
        ax_time.axvline(float(edge), color="tab:red", ls="--", lw=0.8)
    ax_time.set_xlabel("time [s]")
    ax_time.set_ylabel("cluster size K")
    ax_time.set_title("(b) CSD over time (ensemble mean)")
    fig.suptitle(title)
    written.append(save_figure(fig, out_dir / f"{stem_path.stem}_csd.png", dpi))

    fig = new_figure(6.5, 5.5)
    ax = fig.subplots()
    xc, yc = ds["x_centre"].values, ds["y_centre"].values
    dx = float(xc[1] - xc[0]) if xc.size > 1 else 1.0
    extent = (xc[0] - dx / 2, xc[-1] + dx / 2, yc[0] - dx / 2, yc[-1] + dx / 2)
    density = np.ma.masked_where(ds["solid"].values.astype(bool), ds["density"].values)
    image = ax.imshow(density, origin="lower", extent=extent, cmap="viridis")
    walls = np.ma.masked_where(~ds["solid"].values.astype(bool), ds["solid"].values)
    ax.imshow(walls, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.5)
    fig.colorbar(image, ax=ax, label="rho-bar [agents / m^2]")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"time-averaged density ({title})")
    written.append(save_figure(fig, out_dir / f"{stem_path.stem}_density.png", dpi))
    return written
