"""The fit-quality figure: one panel per statistic, the observed curve against the twin runs
of each config (fitted, base) overlaid, each config's distance in the panel's title.

It draws the comparison dataset (`observables.comparison_dataset`, what the fit report's
NetCDF holds), so a report's picture can be redrawn from its file. Distributions are drawn
as cumulative distributions (the quantile curves turned round), lag curves and series
against their x, the density map as the observed map with the twins' contours at twice the
mean density (where the animals crowd).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jelly_analysis_node.figures.canvas import new_figure, save_figure, suptitle
from jelly_analysis_node.viz.palette import FIT_COLOURS, as_floats

DPI = 110
PANEL_INCHES = 3.0
COLUMNS = 4
#: Statistics drawn on logarithmic axes: (x log, y log), in the drawn orientation.
LOG_AXES = {"msd": (True, True), "heading_autocorrelation": (True, False),
            "csd": (True, False)}


def fit_quality_figure(ds, path: str | Path | None = None, *, title: str = "",
                       dpi: float = DPI):
    """The figure of the comparison dataset ``ds``; saved as the PNG ``path`` if given.

    Returns the matplotlib ``Figure`` (and writes nothing without ``path``)."""
    names = [str(n) for n in ds["statistic"].values]
    if not names:
        raise ValueError("the comparison dataset holds no statistic")
    rows = math.ceil(len(names) / COLUMNS)
    columns = min(COLUMNS, len(names))
    fig = new_figure(PANEL_INCHES * columns, PANEL_INCHES * 0.85 * rows + 0.6)
    axes = fig.subplots(rows, columns, squeeze=False).ravel()
    configs = [str(c) for c in ds["config"].values]
    for ax, name in zip(axes, names, strict=False):
        _panel(ax, ds, name, configs)
    for ax in axes[len(names):]:
        ax.set_axis_off()
    handles = [_line_handle(fig, "observed")] + [_line_handle(fig, c) for c in configs]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    suptitle(fig, title or "Fit quality: observed vs twin runs (distance: 0 = identical; "
                           "* = targeted by the fit)")
    if path is not None:
        save_figure(fig, path, dpi)
    return fig


def _colour(config: str):
    return as_floats(FIT_COLOURS.get(config, FIT_COLOURS["base"]))


def _line_handle(fig, config: str):
    from matplotlib.lines import Line2D

    return Line2D([], [], color=_colour(config), lw=2 if config == "observed" else 1.2,
                  label=config)


def _panel(ax, ds, name: str, configs: list[str]) -> None:
    observed = ds[f"{name}_observed"]
    twin = ds[f"{name}_twin"]
    kind = observed.attrs["kind"]
    distance = ds["distance_mean"].sel(statistic=name)
    targeted = bool(ds["targeted"].sel(statistic=name))
    scores = "  ".join(f"{c} {float(distance.sel(config=c)):.3g}" for c in configs)
    ax.set_title(f"{observed.attrs['long_name']}{' *' if targeted else ''}\n{scores}",
                 fontsize=8)
    ax.tick_params(labelsize=7)
    unit = observed.attrs["units"]
    if kind == "map":
        _map_panel(ax, ds, name, configs)
        return
    x = ds[f"{name}_x"].values
    if kind == "distribution":
        # the cumulative distribution: value on x, probability on y
        ax.plot(observed.values, x, color=_colour("observed"), lw=2)
        for c in configs:
            for run in twin.sel(config=c).values:
                ax.plot(run, x, color=_colour(c), lw=1.0, alpha=0.8)
        ax.set_xlabel(f"{name} [{unit}]", fontsize=7)
        ax.set_ylabel("cumulative fraction", fontsize=7)
    else:
        ax.plot(x, observed.values, color=_colour("observed"), lw=2)
        for c in configs:
            for run in twin.sel(config=c).values:
                ax.plot(x, run, color=_colour(c), lw=1.0, alpha=0.8)
        x_attrs = ds[f"{name}_x"].attrs
        ax.set_xlabel(f"{x_attrs['long_name']} [{x_attrs['units']}]", fontsize=7)
        ax.set_ylabel(f"{name} [{unit}]", fontsize=7)
    log_x, log_y = LOG_AXES.get(name, (False, False))
    values = np.concatenate([observed.values.ravel(), twin.values.ravel()])
    positive = values[np.isfinite(values)] > 0
    if log_x and (kind != "distribution" or positive.all()):
        ax.set_xscale("log")
        _plain_ticks(ax.xaxis)
    if log_y and positive.all():
        ax.set_yscale("log")
        _plain_ticks(ax.yaxis)


def _plain_ticks(axis) -> None:
    """Log-axis labels as plain numbers (1, 2, 10), none at the minor ticks."""
    from matplotlib.ticker import LogFormatter, NullFormatter

    axis.set_major_formatter(LogFormatter(labelOnlyBase=False))
    axis.set_minor_formatter(NullFormatter())


def _map_panel(ax, ds, name: str, configs: list[str]) -> None:
    observed = ds[f"{name}_observed"].values
    x = ds[f"{name}_x"].values
    half = (x[1] - x[0]) / 2 if x.size > 1 else 0.5
    extent = (x[0] - half, x[-1] + half, x[0] - half, x[-1] + half)
    ax.imshow(observed, origin="lower", extent=extent, cmap="Oranges", interpolation="nearest")
    crowd = 2.0 * np.nanmean(observed)  # twice the mean density
    for c in configs:
        mean = np.nanmean(ds[f"{name}_twin"].sel(config=c).values, axis=0)
        if np.nanmax(mean) > crowd > np.nanmin(mean):
            ax.contour(x, x, mean, levels=[crowd], colors=[_colour(c)], linewidths=1.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]", fontsize=7)
    ax.set_ylabel("y [m]", fontsize=7)
