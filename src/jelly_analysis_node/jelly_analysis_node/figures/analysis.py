"""Numbers the figure panels show, as plain functions on arrays (no drawing): the analytic
tracer rise J and Gamma_crit, the run-to-run spread, the recruitment region, |C| and the
capped arrows of a flow, the turning shock, and the edges of the time-binned CSD (the CSD's
log-normal fit is ``jelly_analysis_node.statistics.size_distribution``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def fluid_area(sub) -> float:
    """The fluid area A [m^2] of the tank of a results dataset (cells that are not wall)."""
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


def critical_gamma(cfg: dict[str, Any], area: float) -> float:
    """Gamma_crit = J / S_phi2 [1/s]: above this sink rate the tank mean, which saturates at
    J / Gamma, stays below the response threshold S_phi2."""
    return tracer_rate(cfg, area) / cfg["signaling"]["s_phi2"]


def runs_std(values: np.ndarray) -> float:
    """The spread of per-run values: their sample standard deviation, NaN from fewer than
    two finite values."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.std(v, ddof=1)) if v.size > 1 else np.nan


def recruitment_region(tracer: np.ndarray, solid: np.ndarray, cfg: dict[str, Any]) -> np.ndarray:
    """Cells where the tracer response is on: S_phi2 < phi < 1 - S_phi2 (and eps_phi0 > 0)."""
    s2 = cfg["signaling"]["s_phi2"]
    if cfg["signaling"]["eps_phi0"] <= 0:
        return np.zeros_like(solid, dtype=bool)
    return (tracer > s2) & (tracer < 1 - s2) & ~solid


def abs_vorticity(u: np.ndarray, v: np.ndarray, solid: np.ndarray, dx: float) -> np.ndarray:
    """|C| = |dv/dx - du/dy| from cell-centre velocities (central differences; walls NaN).

    An approximation of the solver's face-based vorticity, for pictures."""
    u = np.where(solid, 0.0, u)
    v = np.where(solid, 0.0, v)
    c = np.gradient(v, dx, axis=1) - np.gradient(u, dx, axis=0)
    return np.where(solid, np.nan, np.abs(c))


def capped_flow(u: np.ndarray, v: np.ndarray, solid: np.ndarray):
    """Flow vectors with their length capped at the 90th percentile of the fluid speeds,
    so the jet does not hide the slow recirculation: (u, v, cap)."""
    speed = np.hypot(u, v)
    fluid = speed[~solid & np.isfinite(speed)]
    cap = float(np.percentile(fluid, 90)) if fluid.size else 0.0
    cap = cap if cap > 0 else float(fluid.max()) if fluid.size and fluid.max() > 0 else 1.0
    factor = np.minimum(1.0, cap / np.maximum(speed, 1e-30))
    return u * factor, v * factor, cap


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


def csd_time_edges(csd_time) -> np.ndarray:
    """(B + 1,) edges [s] of the time bins of ``csd_over_time`` from their centres (the
    ``csd_time`` coordinate, bin width in its attribute ``bin_width``)."""
    centres = np.asarray(csd_time.values, dtype=np.float64)
    width = float(csd_time.attrs.get("bin_width", np.diff(centres[:2]).sum() or 1.0))
    return np.concatenate([centres - width / 2, centres[-1:] + width / 2])
