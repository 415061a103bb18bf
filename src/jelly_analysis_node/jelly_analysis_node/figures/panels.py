"""``jelly-sim figures RESULTS [RESULTS ...] --out DIR``: the paper's figure panels as PNG.

RESULTS is a sweep output folder (holding ``results.nc``) or a ``results.nc`` written by
``jelly-sim sweep``. What is drawn follows the sweep file's ``figures:`` block (stored in
results.nc) and, where it says nothing, the shape of the sweep:

========================  ==============================================================
panel (file suffix)       content (paper figure)
========================  ==============================================================
``summary``               mean cluster size N-bar with its spread sigma-bar and the 95th
                          percentile; R_min and R_max (Voronoi); Hex_max (nearest and
                          Voronoi); Phi_max; each against the swept parameter, error bars
                          the run-to-run spread (Figs. 5e-f, 8e-f; 6c-d with ``series``)
``transients``            phi_J (dashed) and phi_tank (solid) against time with the
                          analytic slope J, tau_sat = 1/J and the range of tau*_R (Fig. 6a)
``times``                 tau*_R and tau*_Phi against the swept parameter (Fig. 6b)
``clusters``              a swarm snapshot, each cluster (links < R_c) in its own colour,
                          solitary agents grey (Fig. 3a)
``csd_time``              rho_c(K, t), the run-averaged CSD in time bins, as a colour map
                          with the averaging windows dashed (Fig. 3b)
``csd``                   cluster-size distributions on log axes in the analysis windows
                          with a log-normal fit (Fig. 3c)
``snapshots``             swarm over the tracer, the recruitment region
                          S_phi2 < phi < 1 - S_phi2 marked, flow arrows where the flow
                          moves (Figs. 5a-d, 7, 8a-d, 11, 12a-f)
``flow``                  |C| with the flow, and the decision regions |U| > S_U2
                          (counter-current) and |C| > S_C2 (turbulence avoidance) with the
                          turning shock (:func:`turning_shock`) (Fig. 10)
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
      csd_time: {select: {...}}           # (default: the csd selection, one point for Fig. 3)
      clusters: {select: {...}, time: 100}  # the snapshot nearest 100 s (default: csd's)
      snapshots: {show: [tau_R], rows: d_phi, select: {...}}
      flow: {select: {behaviour: all}, time: 4800}

Everything is drawn from results.nc alone (no run files needed).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

PANELS = ("summary", "transients", "times", "clusters", "csd_time", "csd", "snapshots", "flow",
          "density", "timeseries")
#: The paper's log-normal CSD of Fig. 3c: ln K with mean 0.3 and standard deviation 0.45.
PAPER_LOGNORMAL = (0.3, 0.45)
DPI = 130


class FigureError(ValueError):
    """Results that cannot be drawn (not a results file, an unknown panel ...)."""


# -- loading and selecting --------------------------------------------------------------------

def open_results(path: str | Path):
    """Load a results.nc (or the one inside a sweep folder) into memory."""
    import xarray as xr

    path = Path(path)
    if path.is_dir():
        path = path / "results.nc"
    if not path.exists():
        raise FigureError(f"{path}: no such results file (run `jelly-sim sweep` first)")
    try:
        with xr.open_dataset(path, decode_times=False) as ds:
            ds = ds.load()
    except (OSError, ValueError) as err:
        raise FigureError(f"{path}: not a readable results file ({err})") from err
    if "axes" not in ds.attrs or "done" not in ds:
        raise FigureError(f"{path}: not a sweep results file (no 'axes' attribute)")
    ds.attrs["_path"] = str(path)
    return ds


def axes_of(ds) -> list[str]:
    return list(json.loads(ds.attrs["axes"]))


def hints(ds) -> dict[str, Any]:
    return dict(json.loads(ds.attrs.get("sweep_json", "{}")).get("figures") or {})


def numeric_axes(ds) -> list[str]:
    return [a for a in axes_of(ds) if ds[a].dtype.kind in "iuf"]


NOTES: list[str] = []  # fall-backs taken while drawing (reported by make_figures)


def _match(ds, axis: str, value: Any, strict: bool = False) -> int:
    """Index of ``value`` on ``axis``. A value the sweep lacks (e.g. in a quick variant)
    falls back to the nearest number or the first label, noted in NOTES (or raises if
    ``strict``)."""
    coords = ds[axis].values
    if coords.dtype.kind in "iuf":
        k = int(np.argmin(np.abs(coords.astype(float) - float(value))))
        if not np.isclose(float(coords[k]), float(value), rtol=1e-6, atol=1e-12):
            if strict:
                raise FigureError(f"figures: {axis} = {value} is not in the sweep "
                                  f"({', '.join(f'{v:g}' for v in coords)})")
            NOTES.append(f"{axis} = {value} not in the sweep, nearest {coords[k]:g} drawn")
        return k
    labels = [str(v) for v in coords]
    if str(value) not in labels:
        if strict:
            raise FigureError(f"figures: {axis} = {value} is not in the sweep "
                              f"({', '.join(labels)})")
        NOTES.append(f"{axis} = {value} not in the sweep, {labels[0]} drawn")
        return 0
    return labels.index(str(value))


def select(ds, selection: dict[str, Any] | None, strict: bool = False):
    """Fix some axes at given values (nearest for numbers, see :func:`_match`)."""
    if not selection:
        return ds
    out = ds
    for axis, value in selection.items():
        if axis not in axes_of(ds):
            raise FigureError(f"figures: '{axis}' is not an axis of the sweep "
                              f"({', '.join(axes_of(ds)) or 'none'})")
        out = out.isel({axis: _match(ds, axis, value, strict)})
    return out


def point_iter(ds, free: Sequence[str]):
    """Yield ({axis: value}, point dataset) over every combination of the ``free`` axes."""
    free = [a for a in free if a in ds.dims]
    if not free:
        yield {}, ds
        return
    shape = [ds.sizes[a] for a in free]
    for combo in np.ndindex(*shape):
        sub = ds.isel(dict(zip(free, combo)))
        yield {a: sub[a].item() for a in free}, sub


def point_config(sub) -> dict[str, Any]:
    value = sub["config"].values
    return json.loads(value.item() if hasattr(value, "item") else str(value))


def fmt_value(axis: str, value: Any) -> str:
    return f"{axis} = {value:g}" if isinstance(value, (int, float)) else f"{axis} = {value}"


def label_of(coords: dict[str, Any]) -> str:
    return ", ".join(fmt_value(a, v) for a, v in coords.items())


SYMBOLS = {"eps_phi0": "eps_phi0 [rad/s]", "s_phi2": "S_phi2", "d_phi": "D_phi [m^2/s]",
           "gamma": "Gamma [1/s]", "eps_u0": "eps_U0 [rad/s]", "eps_c0": "eps_C0 [rad/s]"}


def axis_label(ds, axis: str) -> str:
    return SYMBOLS.get(axis, axis)


# -- analytic quantities ---------------------------------------------------------------------

def fluid_area(sub) -> float:
    size = float(sub.attrs["tank_size"])
    solid = np.asarray(sub["solid"].values)
    if solid.ndim > 2:  # stacked over axes: every point shares the tank
        solid = solid.reshape(-1, *solid.shape[-2:])[0]
    dx = size / solid.shape[-1]
    return float((solid == 0).sum() * dx * dx)


def tracer_rate(cfg: dict[str, Any], area: float) -> float:
    """J = C_phi N Omega / (2 pi A): the tank-mean tracer rise [1/s] with uniform agents."""
    return cfg["tracer"]["c_phi"] * cfg["agents"]["n"] * cfg["bell"]["omega"] / (
        2 * math.pi * area)


# -- drawing helpers ------------------------------------------------------------------------

def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _save(fig, path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI[0])
    return path


_DPI = [DPI]  # the resolution of the figures being drawn (make_figures sets it)


def _suptitle(fig, text: str, fontsize: float = 9) -> None:
    """A figure title wrapped to the figure's width (long titles are not cut off)."""
    import textwrap

    width = fig.get_figwidth()
    chars = max(40, int(width * 72 / (fontsize * 0.55)))
    lines = []
    for part in text.split("\n"):
        lines += textwrap.wrap(part, chars) or [""]
    fig.suptitle("\n".join(lines), fontsize=fontsize)


def _title(ds) -> str:
    quick = " (quick run)" if int(ds.attrs.get("quick", 0)) else ""
    done = np.asarray(ds["done"].values)
    per_point = int(ds.sizes.get("run", 1))
    runs = f"M = {per_point} run(s) per point" + (
        "" if done.all() else f" ({int(done.sum())} of {done.size} runs done)")
    paper = f" - paper {ds.attrs['paper']}" if ds.attrs.get("paper") else ""
    return f"{ds.attrs.get('sweep', 'sweep')}{quick}{paper}: {runs}, " \
           f"{float(ds.attrs.get('duration', np.nan)):g} s per run"


def _runs_std(values: np.ndarray) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.std(v, ddof=1)) if v.size > 1 else np.nan


def _colors(n: int):
    from matplotlib import colormaps

    cmap = colormaps["viridis"] if n > 4 else None
    base = ["k", "tab:blue", "tab:red", "tab:green"]
    return [cmap(k / max(1, n - 1) * 0.9) if cmap else base[k] for k in range(n)]


def _set_x(ax, ds, x: str, h: dict[str, Any]) -> None:
    ax.set_xlabel(axis_label(ds, x))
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


def _mark_gamma_crit(ax, ds, h, sub=None) -> None:
    if not h.get("gamma_crit"):
        return
    sub = ds if sub is None else sub
    first = next(point_iter(sub, axes_of(sub)))[1]
    cfg = point_config(first)
    j = tracer_rate(cfg, fluid_area(ds))
    crit = j / cfg["signaling"]["s_phi2"]
    ax.axvline(crit, color="k", ls="--", lw=1,
               label=f"Gamma_crit = J/S_phi2 = {crit:.2g} 1/s")


# -- panels -----------------------------------------------------------------------------------

def fig_summary(ds, h, out: Path, stem: str) -> list[Path]:
    """Figs. 5e-f / 8e-f (one numeric axis) and 6c-d (with a series axis: one line each).

    The paper draws R_min, Hex_max and Phi_max on one panel with two y axes; here they get a
    panel each (with the Voronoi variants beside), which stays readable with several lines."""
    x, series = _x_and_series(ds, h)
    xs = ds[x].values.astype(float)
    lines = list(point_iter(ds, series))
    colors = _colors(len(lines))
    multi = len(lines) > 1
    fig = _figure(12, 8)
    (ax_n, ax_r), (ax_h, ax_p) = fig.subplots(2, 2)
    window = np.atleast_1d(ds.attrs.get("csd_window", [np.nan, np.nan]))

    def errs(sub, name):
        return [_runs_std(v) for v in np.atleast_2d(sub[name].values)]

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
                         label=f"N-bar over {_window_text(ds, which)} ({which}), all points")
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
    _suptitle(fig, f"{_title(ds)}\nmarkers: extremes of the smoothed ensemble mean, window "
                 f"means; error bars: spread (sd) of the per-run values", fontsize=9)
    return [_save(fig, out / f"{stem}_summary.png")]


def _windows(ds) -> dict[str, tuple[float, float]]:
    """The sweep's averaging windows: the CSD window ('clustering') and the named ones."""
    sweep = json.loads(ds.attrs.get("sweep_json", "{}"))
    window = np.atleast_1d(ds.attrs.get("csd_window", [np.nan, np.nan]))
    named = (sweep.get("analysis") or {}).get("windows") or {}
    return {"clustering": (float(window[0]), float(window[-1])),
            **{k: (float(v[0]), float(v[1])) for k, v in named.items()}}


def _window_text(ds, which: str) -> str:
    w = _windows(ds).get(which)
    return f"{w[0]:g}-{w[1]:g} s" if w else which


def fig_transients(ds, h, out: Path, stem: str) -> list[Path]:
    """Fig. 6a: phi_J and phi_tank against time, the J slope, tau_sat and the tau*_R range."""
    spec = h.get("transients") or {}
    sub_all = select(ds, spec.get("select"))
    free = [a for a in axes_of(sub_all) if a in sub_all.dims]
    lines = list(point_iter(sub_all, free))
    colors = _colors(len(lines))
    t = ds["time"].values
    fig = _figure(11, 4.5)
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
    top = np.nanmax([np.nanmax(s["phi_agents_smooth"].values) for _, s in lines] + [1e-9])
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
    _suptitle(fig, f"{_title(ds)}" + (f"; {fixed}" if fixed else ""), fontsize=9)
    return [_save(fig, out / f"{stem}_transients.png")]


def fig_times(ds, h, out: Path, stem: str) -> list[Path]:
    """Fig. 6b: tau*_R (solid, dots) and tau*_Phi (dashed, squares) against the parameter."""
    x, series = _x_and_series(ds, h)
    xs = ds[x].values.astype(float)
    lines = list(point_iter(ds, series))
    colors = _colors(len(lines))
    fig = _figure(6.5, 4.5)
    ax = fig.subplots()
    for (coords, sub), color in zip(lines, colors):
        tag = f" ({label_of(coords)})" if coords else ""
        ax.errorbar(xs, sub["tau_R"].values,
                    yerr=[_runs_std(v) for v in sub["tau_R_run"].values], fmt="o-", lw=2,
                    color=color, capsize=3, label=f"tau*_R{tag}")
        ax.errorbar(xs, sub["tau_tracer_ratio"].values,
                    yerr=[_runs_std(v) for v in sub["tau_tracer_ratio_run"].values],
                    fmt="s--", mfc="none", color=color, capsize=2, label=f"tau*_Phi{tag}")
    _set_x(ax, ds, x, h)
    ax.set_ylabel("time of the extreme [s]")
    ax.set_title("(b) clustering time tau*_R and time of Phi_max tau*_Phi")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    _suptitle(fig, _title(ds), fontsize=9)
    return [_save(fig, out / f"{stem}_times.png")]


def lognormal_fit(sizes: np.ndarray, rho: np.ndarray) -> tuple[float, float, float]:
    """Log-normal fit to rho_c(K) on log axes: (mu, sigma, amplitude).

    rho(K) = amplitude exp(-(ln K - mu)^2 / (2 sigma^2)) / K is a parabola in
    (ln K, ln(rho K)); it is fitted by least squares over the sizes with rho > 0. With fewer
    than three sizes, an upward parabola or a peak far outside the data, the moments of ln K
    under rho are used instead."""
    sizes = np.asarray(sizes, dtype=float)
    rho = np.where(np.isfinite(rho), rho, 0.0)
    keep = rho > 0
    if not keep.any():
        return np.nan, np.nan, np.nan
    ln = np.log(sizes[keep])
    if keep.sum() >= 3:
        c2, c1, c0 = np.polyfit(ln, np.log(rho[keep] * sizes[keep]), 2)
        if c2 < 0:
            sigma = math.sqrt(-1 / (2 * c2))
            mu = -c1 / (2 * c2)
            # a bimodal CSD (a few big clusters among solitary agents) can give a parabola
            # whose peak lies far outside the data: then the moments are the better summary
            if -1.0 <= mu <= ln.max() + 1.0 and sigma <= ln.max() + 1.0:
                return mu, sigma, math.exp(c0 - c1 ** 2 / (4 * c2))
    w = rho[keep] / rho[keep].sum()
    mu = float((w * ln).sum())
    sigma = float(np.sqrt((w * (ln - mu) ** 2).sum()))
    if sigma <= 0:
        return mu, np.nan, np.nan
    shape = np.exp(-(np.log(sizes) - mu) ** 2 / (2 * sigma ** 2)) / sizes
    return mu, sigma, float(rho.sum() / shape.sum())


def lognormal_curve(sizes: np.ndarray, mu: float, sigma: float, amplitude: float = 1.0
                    ) -> np.ndarray:
    """amplitude exp(-(ln K - mu)^2 / (2 sigma^2)) / K (amplitude 1: normalised over sizes)."""
    k = np.asarray(sizes, dtype=float)
    p = np.exp(-(np.log(k) - mu) ** 2 / (2 * sigma ** 2)) / k
    return p * amplitude if amplitude != 1.0 else p / p.sum()


def _integer_log_axis(axis) -> None:
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, ScalarFormatter

    lo, hi = axis.get_view_interval()
    ticks = [v for v in (1, 2, 3, 5, 10, 20, 30, 50, 100, 200, 300, 500, 1000, 2000, 5000)
             if lo * 0.99 <= v <= hi * 1.01]
    axis.set_major_locator(FixedLocator(ticks))
    axis.set_major_formatter(ScalarFormatter())
    axis.set_minor_locator(NullLocator())
    axis.set_minor_formatter(NullFormatter())


def _fig3_selection(h, panel: str) -> dict[str, Any] | None:
    """Fig. 3 shows one point: ``figures.<panel>.select``, else the csd panel's."""
    return (h.get(panel) or {}).get("select", (h.get("csd") or {}).get("select"))


def _fig3_point(ds, h, panel: str):
    """The point of :func:`_fig3_selection` (the first remaining one if that leaves several):
    (point dataset, label)."""
    chosen = _fig3_selection(h, panel)
    sub = select(ds, chosen)
    coords, sub = next(point_iter(sub, [a for a in axes_of(sub) if a in sub.dims]))
    return sub, label_of({**(chosen or {}), **coords})


#: Window colours as in the paper's Fig. 3 (onset green, clustering red; end blue as in 3c).
WINDOW_COLOURS = {"onset": "tab:green", "clustering": "tab:red", "end": "tab:blue"}


def fig_csd_time(ds, h, out: Path, stem: str) -> list[Path]:
    """Fig. 3b: rho_c(K, t) (``csd_over_time``: per-cluster fractions averaged over the frames
    of each time bin and the runs) on a log K axis and log colours; dashed lines: the
    averaging windows of ``csd`` (Fig. 3c)."""
    from matplotlib.colors import LogNorm

    from jelly_analysis_node.analyze import csd_time_edges

    if "csd_over_time" not in ds:
        raise FigureError("csd_time: no csd_over_time in the results (written since the "
                          "time-binned CSD; re-gather with `jelly-sim sweep --aggregate-only`)")
    sub, label = _fig3_point(ds, h, "csd_time")
    rho = np.asarray(sub["csd_over_time"].values, dtype=float)
    rho = np.ma.masked_invalid(np.where(rho > 0, rho, np.nan))
    if not rho.count():
        raise FigureError(f"csd_time: no clusters at {label or 'the point'}")
    largest = int(np.nonzero(rho.count(axis=0))[0].max()) + 1
    edges_k = np.arange(0.5, largest + 1.0)
    edges_t = csd_time_edges(sub["csd_time"])
    fig = _figure(8, 4.8)
    ax = fig.subplots()
    mesh = ax.pcolormesh(edges_t, edges_k, rho[:, :largest].T, norm=LogNorm(),
                         cmap="magma_r", shading="flat")
    fig.colorbar(mesh, ax=ax, label="rho_c(K): fraction of clusters, mean of the runs (log)")
    ax.set_yscale("log")
    ax.set_ylim(0.5, largest + 0.5)
    _integer_log_axis(ax.yaxis)
    for name, (t0, t1) in sorted(_windows(ds).items(), key=lambda item: item[1]):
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
               title="dashed: averaging windows of the CSDs (Fig. 3c)", title_fontsize=8)
    _suptitle(fig, f"{_title(ds)}; {label}", fontsize=9)
    return [_save(fig, out / f"{stem}_csd_time.png")]


def fig_csd(ds, h, out: Path, stem: str) -> list[Path]:
    """Fig. 3c: the CSD in each window on log axes with a log-normal fit."""
    sub, label = _fig3_point(ds, h, "csd")
    sizes = sub["cluster_size"].values
    fig = _figure(7.5, 4.8)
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
                else _window_text(ds, var.removeprefix("csd_")))
        mean_name = ("mean_cluster_size_window" if var == "csd"
                     else f"mean_cluster_size_window_{var.removeprefix('csd_')}")
        ax.plot(sizes[keep], rho[keep], "o-", color=color, ms=4, lw=1,
                label=f"rho_c(K), {text}")
        if mean_name in sub:
            ax.axvline(float(sub[mean_name].values), color=color, lw=0.9,
                       ls="-." if var == "csd" else "--",
                       label=f"N-bar = {float(sub[mean_name].values):.3g} ({text})")
        if var == "csd":
            mu, sigma, amp = lognormal_fit(sizes, rho)
            kk = sizes[: max(2, int(keep.nonzero()[0].max()) + 1)]
            if math.isfinite(sigma) and sigma > 0:
                ax.plot(kk, lognormal_curve(kk, mu, sigma, amp), color="limegreen", lw=3,
                        alpha=0.7, label=f"log-normal fit: ln K mean {mu:.2f}, sd {sigma:.2f}")
            paper = lognormal_curve(kk, *PAPER_LOGNORMAL)
            ax.plot(kk, paper * rho[0] / paper[0], color="darkgreen", lw=1, ls=":",
                    label="paper Fig. 3c: mean 0.3, sd 0.45 (scaled to K = 1)")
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
    _suptitle(fig, f"{_title(ds)}; {label}", fontsize=9)
    return [_save(fig, out / f"{stem}_csd.png")]


def _recruitment(tracer: np.ndarray, solid: np.ndarray, cfg: dict[str, Any]) -> np.ndarray:
    """Cells where the tracer response is on: S_phi2 < phi < 1 - S_phi2 (and eps_phi0 > 0)."""
    s2 = cfg["signaling"]["s_phi2"]
    if cfg["signaling"]["eps_phi0"] <= 0:
        return np.zeros_like(solid, dtype=bool)
    return (tracer > s2) & (tracer < 1 - s2) & ~solid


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
    on = _recruitment(tracer, solid, cfg)
    if on.any():  # small green squares at the cell centres, the tracer stays visible
        xc, yc = np.meshgrid(sub["x_centre"].values, sub["y_centre"].values)
        ax.scatter(xc[on], yc[on], marker="s", s=2.0, c="limegreen", lw=0, alpha=0.75)
    if "snap_u" in sub:
        u = np.asarray(sub["snap_u"].values[run, k_snap], dtype=float)
        v = np.asarray(sub["snap_v"].values[run, k_snap], dtype=float)
        if np.nanmax(np.hypot(u, v)) > 1e-6:
            xc, yc = np.meshgrid(sub["x_centre"].values, sub["y_centre"].values)
            s = slice(1, None, quiver_every)
            uq, vq, cap = _capped(u, v, solid)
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


def fig_snapshots(ds, h, out: Path, stem: str) -> list[Path]:
    """Swarm snapshots over the tracer (Figs. 5a-d, 7, 8a-d, 11, 12a-f)."""
    spec = h.get("snapshots") or {}
    sub_all = select(ds, spec.get("select"))
    labels = [str(s) for s in ds["snapshot"].values]
    show = [str(s) for s in spec.get("show", [])] or (
        ["tau_R"] if "tau_R" in labels and len(labels) <= 2 else labels)
    missing = [s for s in show if s not in labels]
    show = [s for s in show if s in labels]
    if missing:
        NOTES.append(f"snapshots {', '.join(missing)} not kept"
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
    fig = _figure(width, width / n_cols * 0.92 * n_rows + 0.7)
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
    _suptitle(fig, f"{_title(ds)}; each point's first finished run (run 0 unless said). Blue: "
                 f"tracer phi (per-panel scale); black dots: "
                 f"agents; light-green squares: recruitment region S_phi2 < phi < 1 - S_phi2 "
                 f"(eps_phi > 0); orange arrows: flow (the paper draws them green)", fontsize=8)
    return [_save(fig, out / f"{stem}_snapshots.png")]


def abs_vorticity(u: np.ndarray, v: np.ndarray, solid: np.ndarray, dx: float) -> np.ndarray:
    """|C| = |dv/dx - du/dy| from cell-centre velocities (central differences; walls NaN).

    An approximation of the solver's face-based vorticity, for pictures."""
    u = np.where(solid, 0.0, u)
    v = np.where(solid, 0.0, v)
    c = np.gradient(v, dx, axis=1) - np.gradient(u, dx, axis=0)
    return np.where(solid, np.nan, np.abs(c))


def _capped(u: np.ndarray, v: np.ndarray, solid: np.ndarray):
    """Flow vectors with their length capped at the 90th percentile of the fluid speeds,
    so the jet does not hide the slow recirculation: (u, v, cap)."""
    speed = np.hypot(u, v)
    fluid = speed[~solid & np.isfinite(speed)]
    cap = float(np.percentile(fluid, 90)) if fluid.size else 0.0
    cap = cap if cap > 0 else float(fluid.max()) if fluid.size and fluid.max() > 0 else 1.0
    factor = np.minimum(1.0, cap / np.maximum(speed, 1e-30))
    return u * factor, v * factor, cap


def _snapshot_of(ds, selection, time, panel: str):
    """The first point of ``selection``, its first finished run and the kept snapshot
    nearest ``time`` [s] (None: the last): (coords, point dataset, run, snapshot index)."""
    sub = select(ds, selection)
    coords, sub = next(point_iter(sub, [a for a in axes_of(sub) if a in sub.dims]))
    done = np.flatnonzero(np.asarray(sub["done"].values).ravel())
    if done.size == 0:
        raise FigureError(f"{panel}: no finished run at {label_of(coords) or 'the point'}")
    run = int(done[0])
    times = sub["snapshot_time"].values[run]
    wanted = float(times[-1] if time is None else time)
    k = int(np.nanargmin(np.abs(times - wanted)))
    if abs(times[k] - wanted) > 1.0:
        NOTES.append(f"no snapshot at {wanted:g} s kept, the nearest ({times[k]:g} s) drawn")
    return coords, sub, run, k


def cluster_labels(x: np.ndarray, y: np.ndarray, cluster_radius: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's cluster from :func:`jelly_analysis_node.statistics.find_clusters` (links
    shorter than R_c; label 0 the largest, -1 a lost track) and the cluster sizes."""
    from jelly_analysis_node.statistics import FrameNeighbours, find_clusters

    neighbours = FrameNeighbours(np.column_stack([x, y]))
    clusters = find_clusters(neighbours, cluster_radius)
    return neighbours.to_agents(clusters.labels, fill=-1), clusters.sizes


CLUSTER_PALETTE = "tab20"  # qualitative; cluster labels cycle through its colours but the greys
SOLITARY_GREY = (0.65, 0.65, 0.65)


def _cluster_palette() -> np.ndarray:
    """tab20 without its two greys (reserved for solitary agents): 18 colours."""
    from matplotlib import colormaps

    colours = np.asarray(colormaps[CLUSTER_PALETTE].colors)
    return colours[np.ptp(colours, axis=1) > 0.01]


def _in_clusters(labels: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """(N,) bool: the agent belongs to a cluster of K >= 2 (label -1: a lost track)."""
    labels = np.asarray(labels)
    return (labels >= 0) & (np.asarray(sizes)[np.maximum(labels, 0)] >= 2)


def cluster_colours(labels: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """(N, 3) RGB per agent: its cluster's colour (by label) if the cluster has K >= 2,
    grey for solitary agents and lost tracks."""
    palette = _cluster_palette()
    return np.where(_in_clusters(labels, sizes)[:, None],
                    palette[np.asarray(labels) % len(palette)], SOLITARY_GREY)


def fig_clusters(ds, h, out: Path, stem: str) -> list[Path]:
    """Fig. 3a: one snapshot's decomposition into clusters (links shorter than R_c), each
    cluster (K >= 2) in its own colour, solitary agents grey, over the tank."""
    from matplotlib.lines import Line2D

    selection = _fig3_selection(h, "clusters")
    coords, sub, run, k = _snapshot_of(ds, selection, (h.get("clusters") or {}).get("time"),
                                       "clusters")
    cfg = point_config(sub)
    r_c = float(ds.attrs["cluster_radius"])
    x = np.asarray(sub["snap_x"].values[run, k], dtype=float)
    y = np.asarray(sub["snap_y"].values[run, k], dtype=float)
    labels, sizes = cluster_labels(x, y, r_c)
    colours = cluster_colours(labels, sizes)
    member = _in_clusters(labels, sizes)
    palette = _cluster_palette()
    size = cfg["tank"]["size"]
    solid = np.asarray(sub["solid"].values).astype(bool)
    fig = _figure(6.4, 6.2)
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
        Line2D([], [], ls="", marker="o", color=palette[0], mec="k", mew=0.3,
               label=f"cluster member ({int(member.sum())}), one colour per cluster "
                     f"(colours repeat after {len(palette)})"),
        Line2D([], [], ls="", marker="o", color=SOLITARY_GREY,
               label=f"solitary agent, K = 1 ({int((~member).sum())})")],
        fontsize=8, loc="outside lower center", ncol=1)
    where = label_of({**(selection or {}), **coords})
    _suptitle(fig, f"{_title(ds)}; {where + ', ' if where else ''}run {run}", fontsize=8)
    return [_save(fig, out / f"{stem}_clusters.png")]


def turning_shock(x: np.ndarray, y: np.ndarray, u: np.ndarray, v: np.ndarray,
                  solid: np.ndarray, s_u2: float) -> list[np.ndarray]:
    """The turning shock (paper Fig. 10b, green line), defined operationally: the parts of
    the contour |U| = S_U2, the edge of the counter-current region |U| > S_U2, where the
    flow carries agents into that region, U . grad|U| > 0.

    ``x`` (nx,), ``y`` (ny,) cell centres [m], ``u``, ``v`` (ny, nx) [m/s]. The contour is
    matplotlib's (contourpy) on the cell-centre speeds with the walls masked; U . grad|U|
    (central differences, U = 0 in the walls as in :func:`abs_vorticity`) is interpolated
    bilinearly onto the contour's vertices and every contour line is cut into its runs of
    vertices where it is positive. Returns (P, 2) polylines [m], none if the contour is
    empty."""
    import contourpy
    from scipy.interpolate import RegularGridInterpolator

    u = np.where(solid, 0.0, u)
    v = np.where(solid, 0.0, v)
    speed = np.hypot(u, v)
    grad_y, grad_x = np.gradient(speed, y, x)
    inflow = np.where(solid, np.nan, u * grad_x + v * grad_y)
    lines = contourpy.contour_generator(x, y, np.ma.masked_where(solid, speed),
                                        line_type="Separate").lines(s_u2)
    at_vertices = RegularGridInterpolator((y, x), inflow, bounds_error=False, fill_value=np.nan)
    shock = []
    for line in lines:
        into = at_vertices(line[:, ::-1]) > 0
        closed = line.shape[0] > 2 and np.allclose(line[0], line[-1])
        if closed and into.all():
            shock.append(line)
            continue
        if closed and into[0]:  # start the loop at a vertex outside, so no run wraps around
            shift = int(np.argmin(into))
            line, into = np.roll(line[:-1], -shift, axis=0), np.roll(into[:-1], -shift)
            line, into = np.vstack([line, line[:1]]), np.append(into, into[0])
        edges = np.diff(np.concatenate([[0], into.astype(np.int8), [0]]))
        for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            if stop - start >= 2:
                shock.append(line[start:stop])
    return shock


def fig_flow(ds, h, out: Path, stem: str) -> list[Path]:
    """Fig. 10: |C| with the flow; decision regions |U| > S_U2 and |C| > S_C2 and the
    turning shock (green): the edge |U| = S_U2 where the flow enters the counter-current
    region, U . grad|U| > 0 (:func:`turning_shock`)."""
    from matplotlib.colors import LogNorm

    if "snap_u" not in ds or not np.nanmax(np.abs(ds["snap_u"].values)) > 0:
        raise FigureError("flow: the results hold no flow (U = 0 in every snapshot)")
    spec = h.get("flow") or {}
    coords, sub, run, k = _snapshot_of(ds, spec.get("select"), spec.get("time"), "flow")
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
    fig = _figure(12, 5.4)
    ax_a, ax_b = fig.subplots(1, 2)
    positive = np.where(c > 0, c, np.nan)
    lo = max(np.nanpercentile(positive, 2) if np.isfinite(positive).any() else 1e-5, 1e-6)
    hi = max(np.nanmax(positive) if np.isfinite(positive).any() else 1e-3, lo * 10)
    im = ax_a.imshow(np.ma.masked_invalid(positive), origin="lower", extent=extent,
                     cmap="magma_r", norm=LogNorm(lo, hi), interpolation="nearest")
    fig.colorbar(im, ax=ax_a, label="|C| [1/s]", shrink=0.85)
    s = slice(1, None, 2)
    uq, vq, cap = _capped(u, v, solid)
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
    _suptitle(fig, f"{_title(ds)}; {where + ', ' if where else ''}run {run}; |C| from cell-centre "
                 f"velocities (central differences)", fontsize=9)
    return [_save(fig, out / f"{stem}_flow.png")]


def fig_density(ds, h, out: Path, stem: str) -> list[Path]:
    """Fig. 12g-l: time-averaged densities rho-bar, one panel per point (log colours)."""
    from matplotlib.colors import LogNorm

    free = [a for a in axes_of(ds) if a in ds.dims]
    points = list(point_iter(select(ds, (h.get("density") or {}).get("select")), free))
    n_cols = min(len(points), 3 if len(points) in (3, 6, 9) else 4)
    n_rows = math.ceil(len(points) / n_cols)
    fig = _figure(3.6 * n_cols + 1.0, 3.3 * n_rows + 0.6)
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
    _suptitle(fig, f"{_title(ds)}; time-averaged density over {window}, runs averaged; "
                 f"light grey: never visited", fontsize=8)
    return [_save(fig, out / f"{stem}_density.png")]


def fig_timeseries(ds, h, out: Path, stem: str) -> list[Path]:
    """Overview: R, Hex, Phi and mean cluster size against time, every point."""
    free = [a for a in axes_of(ds) if a in ds.dims]
    points = list(point_iter(ds, free))
    colors = _colors(len(points))
    t = ds["time"].values
    fig = _figure(12, 7)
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
    _suptitle(fig, f"{_title(ds)}: smoothed ensemble means, bands = spread between runs",
                 fontsize=9)
    return [_save(fig, out / f"{stem}_timeseries.png")]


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
    head = (f"{_title(ds)}; window {window[0]:g}-{window[-1]:g} s, R_c = "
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
            spread = _runs_std(sub[per_run].values) if per_run in sub else np.nan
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


def default_panels(ds) -> list[str]:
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
    _DPI[0] = dpi
    table = Path(out) / f"{stem}_table.md"
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text(summary_table(ds))
    log(f"wrote {table}")
    for name in chosen:
        NOTES.clear()
        try:
            written += DRAW[name](ds, h, Path(out), stem)
        except FigureError as err:
            if panels:
                raise
            log(f"{stem}: skipped {name}: {err}")
        for note in NOTES:
            log(f"{stem} {name}: {note}")
    return written


# -- command line ----------------------------------------------------------------------------------

def cmd_figures(args: argparse.Namespace) -> int:
    written = []
    try:
        for results in args.results:
            written += make_figures(results, args.out, args.panels,
                                    log=lambda line: print(line, file=sys.stderr),
                                    dpi=args.dpi)
    except FigureError as err:
        print(f"jelly-sim figures: {err}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path}")
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", nargs="+", metavar="RESULTS",
                   help="sweep output folder(s) or results.nc file(s)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the PNG files")
    p.add_argument("--panels", nargs="+", choices=PANELS, default=None,
                   help="panels to draw (default: the sweep file's figures.panels, else by "
                        "the sweep's shape)")
    p.add_argument("--dpi", type=int, default=DPI, help=f"resolution (default {DPI})")


def register_cli(subparsers) -> argparse.ArgumentParser:
    """Add the ``figures`` subcommand to an argparse subparsers object (sets ``func``)."""
    p = subparsers.add_parser(
        "figures", help="the paper's figure panels from sweep results -> PNG",
        description="Draw the paper's figure panels (summary against the swept parameter, "
                    "transients, clustering times, CSDs, snapshots, flow, density) from "
                    "the results.nc of `jelly-sim sweep`.")
    add_arguments(p)
    p.set_defaults(func=cmd_figures)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="jelly-sim figures",
                                     description=__doc__.split("\n")[0])
    add_arguments(parser)
    return cmd_figures(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
