"""Numbers the figure panels show, as plain functions on arrays (no drawing): the analytic
tracer rise J and Gamma_crit, the run-to-run spread, the recruitment region, |C| and the
capped arrows of a flow, and the edges of the time-binned CSD (the CSD's log-normal fit is
``jelly_analysis_node.statistics.size_distribution``, the turning shock
``jelly_analysis_node.inflow``).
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


def csd_time_edges(csd_time) -> np.ndarray:
    """(B + 1,) edges [s] of the time bins of ``csd_over_time`` from their centres (the
    ``csd_time`` coordinate, bin width in its attribute ``bin_width``)."""
    centres = np.asarray(csd_time.values, dtype=np.float64)
    width = float(csd_time.attrs.get("bin_width", np.diff(centres[:2]).sum() or 1.0))
    return np.concatenate([centres - width / 2, centres[-1:] + width / 2])
