"""The paper's measures of one frame on a `FrameNeighbours`: R_n, Hex_m (nearest and
Delaunay neighbours), the tracer at the agents and Phi, the density map."""

from __future__ import annotations

import numba as nb
import numpy as np

from jelly_analysis_node.statistics.neighbours import M_NEAREST, N_NEAREST, FrameNeighbours
from jelly_analysis_node.statistics.tank import TankGeometry

HEXATIC_SYMMETRY = 6


@nb.njit(cache=True, inline="always")
def _add_bond(dx, dy, acc):
    """Add exp(6 i delta) of the bond (dx, dy) to acc = [re, im, count, sum r^2].

    (z / |z|)^6 = (z^2 / |z|^2)^3 in real arithmetic; a zero bond has no direction and only
    adds its r^2 (= 0)."""
    r2 = dx * dx + dy * dy
    acc[3] += r2
    if r2 > 0.0:
        c = (dx * dx - dy * dy) / r2  # cos 2 delta
        s = 2.0 * dx * dy / r2  # sin 2 delta
        acc[0] += c * (c * c - 3.0 * s * s)
        acc[1] += s * (3.0 * c * c - s * s)
        acc[2] += 1.0


@nb.njit(cache=True, fastmath=False)
def _bond_order_rows(x, y, index, psi_re, psi_im):
    """psi_6 over the neighbours ``index`` (P, k) of every point; NaN without a direction."""
    acc = np.zeros(4)
    for p in range(index.shape[0]):
        acc[:] = 0.0
        for c in range(index.shape[1]):
            q = index[p, c]
            _add_bond(x[q] - x[p], y[q] - y[p], acc)
        psi_re[p] = acc[0] / acc[2] if acc[2] > 0 else np.nan
        psi_im[p] = acc[1] / acc[2] if acc[2] > 0 else np.nan


@nb.njit(cache=True, fastmath=False)
def _bond_order_edges(x, y, edges, r2_mean, psi_re, psi_im):
    """psi_6 and the mean squared bond length of every point over undirected ``edges``.

    A bond and its reverse have the same exp(6 i delta) and r^2, so each edge adds the same
    to both ends."""
    p = x.size
    total = np.zeros((p, 4))
    degree = np.zeros(p)
    bond = np.zeros(4)
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        bond[:] = 0.0
        _add_bond(x[b] - x[a], y[b] - y[a], bond)
        for c in range(4):
            total[a, c] += bond[c]
            total[b, c] += bond[c]
        degree[a] += 1.0
        degree[b] += 1.0
    for q in range(p):
        r2_mean[q] = total[q, 3] / degree[q] if degree[q] > 0 else np.nan
        psi_re[q] = total[q, 0] / total[q, 2] if total[q, 2] > 0 else np.nan
        psi_im[q] = total[q, 1] / total[q, 2] if total[q, 2] > 0 else np.nan


@nb.njit(cache=True, fastmath=False)
def _tracer_at_points(x, y, tracer, solid, dx, out):
    """Tracer at each point, bilinear over the four surrounding cell centres (clamped to the
    grid) with solid corners dropped and the weights renormalised; NaN if no fluid weight.

    The same rule as the simulation's ``corner_weights`` / ``fluid_weights`` in
    ``jelly_sim_node.physics.grid``, restated here so the analysis reads observed data without the
    simulation core."""
    ny, nx = tracer.shape
    for p in range(x.size):
        fx = x[p] / dx - 0.5
        fy = y[p] / dx - 0.5
        i0 = min(max(int(np.floor(fx)), 0), nx - 2)
        j0 = min(max(int(np.floor(fy)), 0), ny - 2)
        wx = min(max(fx - i0, 0.0), 1.0)
        wy = min(max(fy - j0, 0.0), 1.0)
        total = 0.0
        value = 0.0
        for dj in range(2):
            for di in range(2):
                if not solid[j0 + dj, i0 + di]:
                    w = (wx if di else 1.0 - wx) * (wy if dj else 1.0 - wy)
                    total += w
                    value += w * tracer[j0 + dj, i0 + di]
        out[p] = value / total if total > 0.0 else np.nan


def _voronoi_bonds(neighbours: FrameNeighbours) -> tuple[np.ndarray, np.ndarray]:
    """(<r^2> over Delaunay neighbours (P,) [m^2], psi_6 (P,) complex), cached per frame."""
    cached = neighbours._cache.get("voronoi")
    if cached is None:
        p = neighbours.n_agents
        r2, re, im = np.empty(p), np.empty(p), np.empty(p)
        _bond_order_edges(neighbours.x, neighbours.y, neighbours.delaunay_edges(), r2, re, im)
        cached = neighbours._cache["voronoi"] = (r2, re + 1j * im)
    return cached


def mean_square_distance(neighbours: FrameNeighbours,
                         n: int | str = N_NEAREST) -> tuple[float, np.ndarray]:
    """R_n = sqrt(< <r^2>_n >_N) [m] and the per-point <r^2>_n (P,) [m^2].

    ``n`` is a neighbour count (the n nearest) or ``"voronoi"`` (all Delaunay neighbours).
    NaN with fewer than two agents."""
    if n == "voronoi":
        r2_point = _voronoi_bonds(neighbours)[0]
    else:
        distance, _ = neighbours.nearest(int(n))
        if distance.shape[1] == 0:
            r2_point = np.full(neighbours.n_agents, np.nan)
        else:
            r2_point = np.einsum("ij,ij->i", distance, distance) / distance.shape[1]
    return _sqrt_nanmean(r2_point), r2_point


def hexatic_order(neighbours: FrameNeighbours,
                  m: int | str = M_NEAREST) -> tuple[float, np.ndarray]:
    """Hex_m = < |< exp(6 i delta) >_m| >_N [1] and the per-point complex psi_6 (P,).

    ``m`` is a neighbour count or ``"voronoi"``. delta is the angle of the bond to each
    neighbour against the x axis (east). NaN where an agent has no bond with a direction."""
    if m == "voronoi":
        psi = _voronoi_bonds(neighbours)[1]
    else:
        _, index = neighbours.nearest(int(m))
        p = neighbours.n_agents
        re, im = np.empty(p), np.empty(p)
        _bond_order_rows(neighbours.x, neighbours.y, index, re, im)
        psi = re + 1j * im
    return finite_mean(np.abs(psi)), psi


def tracer_at(points: np.ndarray, tracer: np.ndarray, tank: TankGeometry) -> np.ndarray:
    """Tracer at points (P, 2) [m] from the cell-centre field ``tracer`` (ny, nx).

    Bilinear over the square of four cell centres around each point, solid corners dropped
    and the weights renormalised (walls hold no tracer): the rule the simulated agents sense
    the tracer by. NaN where all four corners are solid."""
    out = np.empty(points.shape[0])
    _tracer_at_points(np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1]),
                      np.ascontiguousarray(tracer, dtype=np.float64), tank.solid,
                      float(tank.dx), out)
    return out


def tracer_ratio(points: np.ndarray, tracer: np.ndarray,
                 tank: TankGeometry) -> tuple[float, float, float, np.ndarray]:
    """Phi = phi_J / phi_tank, phi_J = <phi>_N, phi_tank = <phi>_fluid cells, and the tracer
    at each point (P,). Phi is NaN while the tank holds no tracer (phi_tank = 0)."""
    tracer = np.asarray(tracer, dtype=np.float64)
    if tracer.shape != tank.solid.shape:
        raise ValueError(f"tracer shape {tracer.shape} != grid {tank.solid.shape}")
    at_points = tracer_at(points, tracer, tank)
    phi_agents = finite_mean(at_points)
    phi_tank = float(tracer[~tank.solid].mean())
    ratio = phi_agents / phi_tank if phi_tank > 0 else np.nan
    return ratio, phi_agents, phi_tank, at_points


def density_map(points: np.ndarray, tank: TankGeometry) -> np.ndarray:
    """Agents per cell over the cell area [1/m^2], (ny, nx); points outside the tank are
    not counted."""
    dx, nx = tank.dx, tank.cells
    i = np.floor(points[:, 0] / dx)
    j = np.floor(points[:, 1] / dx)
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < nx)
    cell = (j[inside] * nx + i[inside]).astype(np.intp)
    return np.bincount(cell, minlength=nx * nx).reshape(nx, nx) / (dx * dx)


def finite_mean(values: np.ndarray) -> float:
    """Mean over the finite entries, NaN if there is none."""
    total = values.sum()
    if np.isfinite(total):  # the usual case: no NaN, one pass
        return float(total / values.size) if values.size else np.nan
    finite = np.isfinite(values)
    return float(values[finite].mean()) if finite.any() else np.nan


def _sqrt_nanmean(values: np.ndarray) -> float:
    return float(np.sqrt(finite_mean(values)))
