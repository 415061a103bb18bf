"""The live twin in one picture: the simulated and the observed tank side by side at the same
scale (agents coloured by cluster, walls grey), and a metric over time for both streams with
the forecasts of it (ensemble mean and range at each forecast's valid time)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jelly_analysis_node.figures.canvas import new_figure, save_figure
from jelly_analysis_node.statistics import cluster_labels
from jelly_analysis_node.viz.palette import STREAM_COLOURS, as_floats, cluster_colours

DPI = 110  # [dots per inch]


class TankView(NamedTuple):
    """One stream's frame: positions (N, 2) [m] (NaN = not seen), headings (N,) [rad] or None,
    and the stamp [s]."""

    positions: np.ndarray
    theta: np.ndarray | None
    time: float


class ForecastPoint(NamedTuple):
    """A forecast of the plotted metric at its valid time t0 + H: mean and ensemble range."""

    time: float
    mean: float
    low: float
    high: float


def twin_figure(path: str | Path, solid: np.ndarray, size: float, cluster_radius: float,
                views: Mapping[str, TankView], series: Mapping[str, Sequence[tuple[float, float]]],
                forecasts: Sequence[ForecastPoint] = (), metric: str = "R_6 [m]",
                title: str = "", dpi: float = DPI):
    """PNG ``path``: one tank panel per stream of ``views`` ("sim", "observed"), all on the
    tank's extent [0, ``size``]^2, then ``metric`` over time per stream of ``series`` ((t,
    value) pairs) with ``forecasts``. Returns the figure."""
    fig = new_figure(6.0 * len(views) + 6.5, 6.0, layout="tight")
    axes = fig.subplots(1, len(views) + 1)
    extent = (0, size, 0, size)
    walls = np.ma.masked_where(~solid, np.ones(solid.shape))
    for ax, (stream, view) in zip(axes, views.items()):
        ax.imshow(walls, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6)
        seen = np.isfinite(view.positions).all(axis=1)
        p = view.positions[seen]
        labels, _ = cluster_labels(p, cluster_radius)
        ax.scatter(p[:, 0], p[:, 1], s=6, c=as_floats(cluster_colours(labels)),
                   edgecolors=[as_floats(STREAM_COLOURS[stream])], linewidths=0.4)
        if view.theta is not None and np.isfinite(view.theta[seen]).any():
            th = view.theta[seen]
            tick = 0.015 * size
            ax.quiver(p[:, 0], p[:, 1], np.cos(th) * tick, np.sin(th) * tick, angles="xy",
                      scale_units="xy", scale=1, width=0.0015)
        ax.set(xlim=(0, size), ylim=(0, size), xlabel="x [m]", ylabel="y [m]", aspect="equal",
               title=f"{stream}: {int(seen.sum())} animals at t = {view.time:.1f} s")
    ax = axes[-1]
    for stream, points in series.items():
        if points:
            t, v = np.asarray(points, dtype=np.float64).T
            ax.plot(t, v, color=as_floats(STREAM_COLOURS[stream]), label=stream)
    if forecasts:
        f = np.asarray(forecasts, dtype=np.float64)
        ax.errorbar(f[:, 0], f[:, 1], yerr=[f[:, 1] - f[:, 2], f[:, 3] - f[:, 1]], fmt="o",
                    color=as_floats(STREAM_COLOURS["forecast"]), capsize=3,
                    label="forecast (ensemble mean, range)")
    ax.set(xlabel="time [s]", ylabel=metric, title=f"{metric}: twin, tank and forecasts")
    ax.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    save_figure(fig, path, dpi)
    return fig
