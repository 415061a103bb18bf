"""2D incompressible Navier-Stokes on the tank's MAC grid: the inflow tank and its validation.

``rho (dU/dt + U . grad U) = -grad p + mu lap U``, ``div U = 0`` (MODEL.md, "Flow"), solved with
a projection (fractional-step) method on the grid of `grid.Grid` (u on west faces, v on south
faces, pressure at centres; see grid.py):

1. Predictor: ``u* = u^n + dt [(1 + r/2) A^n - (r/2) A^(n-1) + D^n]`` with the advection
   ``A = -div(U u)`` in conservative flux form, the advected velocity interpolated by QUICK
   (Leonard 1979; third-order upwind-biased, linear where the far-upstream face is in a wall),
   in Adams-Bashforth 2 (r = dt_n / dt_(n-1); the first step, and a step more than twice the
   previous one, take forward Euler), and the diffusion ``D = nu lap u`` (nu = mu/rho, five-point
   Laplacian) in forward Euler, whose stability range on the real axis is twice that of AB2.
2. Outlets: zero normal gradient, ``u_outlet = u*`` of the face one cell inside, negative
   (inflowing) values clipped to 0, then rescaled so the total outflow equals the total inflow
   exactly (global mass conservation; it makes the pressure problem solvable).
3. Projection: ``lap psi = div u*`` on the fluid cells with zero normal gradient at every wall,
   inlet and outlet (their normal velocity is prescribed), ``u^(n+1) = u* - grad psi``; the
   pressure is ``p = rho psi / dt``. The Laplacian is assembled and LU-factorised (scipy splu)
   once per geometry; its constant null space is removed by pinning psi = 0 in one cell of each
   connected fluid region, which is exact because the right-hand side sums to zero there.

Boundary conditions. Solid cells are no-slip walls: the normal velocity on a face between a
fluid and a solid cell is 0 (or the inlet/outlet value); the tangential velocity enters the
stencils through ghost faces inside the solid, ``u_ghost = 2 U_wall - u``, so it vanishes on the
wall itself (``U_wall`` is the lid speed on the north wall, else 0). Inlets (`params.Segment`
on the outer wall, cells from `Grid.segment_cells`) prescribe the normal velocity
``flow.inflow_speed`` into the tank on the faces between the inlet wall cells and the fluid,
with zero tangential velocity (plug inflow). The lid (``flow.lid_speed`` > 0) drives the north
wall eastwards: the lid-driven cavity, Re = rho lid_speed L / mu with L the edge of the fluid
square, (cells - 2) dx.

Time step (fixed, documented in `stable_time_step`): ``dt = cfl / ((|u|max + |v|max)/dx +
4 nu/dx^2)``, the combined explicit advection-diffusion limit, evaluated with |u|max = |v|max =
U_ref, the largest prescribed speed (lid, inflow, mean outflow). Should the flow ever become
faster (a guard checks every step), dt is reduced to 0.9 of the limit of the current flow; it
never grows. The cavity tests run stably up to cfl = 1. On the paper's tank (90 m, 41 cells,
0.1 m/s, nu = 0.002 m^2/s) dt = 5.4 s at cfl = 0.5, reduced once to 4.85 s as the jet forms.

Face arrays ``u`` (ny, nx+1) and ``v`` (ny+1, nx) follow grid.py; faces with a solid cell on
either side hold 0, except inlet and outlet faces (their normal velocity) and the faces inside
the north wall, which hold the lid speed.

`NavierStokes.snapshot` gives the current flow as a `snapshots.FlowSnapshot`; the agents read
the solver through `providers.SolverFlow`, and ``jelly-sim flow`` writes its snapshots to a flow
file (`flow_file`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse import csgraph

from jelly_sim_node.flow.snapshots import FlowSnapshot
from jelly_sim_node.params import Flow, Segment
from jelly_sim_node.physics.grid import Grid

log = logging.getLogger(__name__)

# Face classes.
INTERIOR = 0  # both cells fluid: the momentum equation is solved here
FIXED = 1  # a wall face (fluid | solid): prescribed normal velocity, 0 or the inflow speed
OUTLET = 2  # a wall face of an outlet segment: zero-gradient outflow, rescaled
GHOST = 3  # inside the solid (both cells solid) or on the tank edge: ghost value for no slip


# -- kernels ---------------------------------------------------------------------------------

@nb.njit(cache=True, inline="always")
def _interp(q_up, q_down, q_far, far_ok):
    """The advected quantity at a flux point: QUICK from the upstream, downstream and
    far-upstream values, linear when the far-upstream value is not available."""
    if far_ok:
        return 0.75 * q_up + 0.375 * q_down - 0.125 * q_far
    return 0.5 * (q_up + q_down)


@nb.njit(cache=True, fastmath=False)
def momentum_rhs(a, b, cls, wall_speed, nu, dx, advection_out, diffusion_out):
    """-div(U a) and nu lap a for the velocity component ``a`` normal to the faces along
    axis 1, on its INTERIOR faces (0 elsewhere).

    a: (n0, n1+1) the component (u, or v transposed); b: (n0+1, n1) the other component
    (v, or u transposed); cls: face classes of ``a``; wall_speed: tangential wall velocity
    for GHOST faces of ``a`` (the lid); advection_out, diffusion_out: (n0, n1+1) [m/s^2].
    Called with transposed views for v, so one kernel serves both components."""
    n0, n1p = a.shape
    inv_dx = 1.0 / dx
    for j in range(n0):
        for i in range(n1p):
            if cls[j, i] != INTERIOR:
                advection_out[j, i] = 0.0
                diffusion_out[j, i] = 0.0
                continue
            c = a[j, i]
            east = a[j, i + 1]
            west = a[j, i - 1]
            # neighbours across axis 0: ghost values reflect across the wall (no slip)
            if cls[j + 1, i] == GHOST:
                north = 2.0 * wall_speed[j + 1, i] - c
                north_real = False
            else:
                north = a[j + 1, i]
                north_real = True
            if cls[j - 1, i] == GHOST:
                south = 2.0 * wall_speed[j - 1, i] - c
                south_real = False
            else:
                south = a[j - 1, i]
                south_real = True

            # fluxes along axis 1 at the two cell centres beside the face
            vel = 0.5 * (c + east)
            if vel >= 0.0:
                ok = i - 1 >= 0 and cls[j, i - 1] != GHOST
                q = _interp(c, east, west, ok)
            else:
                ok = i + 2 < n1p and cls[j, i + 2] != GHOST
                q = _interp(east, c, a[j, i + 2] if ok else 0.0, ok)
            flux_e = vel * q
            vel = 0.5 * (west + c)
            if vel >= 0.0:
                ok = i - 2 >= 0 and cls[j, i - 2] != GHOST
                q = _interp(west, c, a[j, i - 2] if ok else 0.0, ok)
            else:
                ok = cls[j, i + 1] != GHOST
                q = _interp(c, west, east, ok)
            flux_w = vel * q

            # fluxes along axis 0 at the two corners beside the face
            vel = 0.5 * (b[j + 1, i - 1] + b[j + 1, i])
            if vel >= 0.0:
                ok = north_real and south_real
                q = _interp(c, north, south, ok)
            else:
                ok = north_real and j + 2 < n0 and cls[j + 2, i] != GHOST
                q = _interp(north, c, a[j + 2, i] if ok else 0.0, ok)
            flux_n = vel * q
            vel = 0.5 * (b[j, i - 1] + b[j, i])
            if vel >= 0.0:
                ok = south_real and j - 2 >= 0 and cls[j - 2, i] != GHOST
                q = _interp(south, c, a[j - 2, i] if ok else 0.0, ok)
            else:
                ok = south_real and north_real
                q = _interp(c, south, north, ok)
            flux_s = vel * q

            advection_out[j, i] = -(flux_e - flux_w + flux_n - flux_s) * inv_dx
            diffusion_out[j, i] = nu * (east + west + north + south - 4.0 * c) * inv_dx * inv_dx


@nb.njit(cache=True, fastmath=False)
def face_divergence(u, v, solid, dx, out):
    """div U at cell centres, (ny, nx) [1/s]; 0 in solid cells."""
    ny, nx = solid.shape
    for j in range(ny):
        for i in range(nx):
            if solid[j, i]:
                out[j, i] = 0.0
            else:
                out[j, i] = (u[j, i + 1] - u[j, i] + v[j + 1, i] - v[j, i]) / dx


@nb.njit(cache=True, fastmath=False)
def subtract_gradient(u, v, psi, u_cls, v_cls, dx):
    """u -= d psi/dx, v -= d psi/dy on the INTERIOR faces (in place)."""
    ny, nxp = u.shape
    for j in range(ny):
        for i in range(nxp):
            if u_cls[j, i] == INTERIOR:
                u[j, i] -= (psi[j, i] - psi[j, i - 1]) / dx
    nyp, nx = v.shape
    for j in range(nyp):
        for i in range(nx):
            if v_cls[j, i] == INTERIOR:
                v[j, i] -= (psi[j, i] - psi[j - 1, i]) / dx


# -- geometry --------------------------------------------------------------------------------

@dataclass(frozen=True)
class _WallFaces:
    """Faces of one kind (inlet or outlet) on the outer wall: which array, where, the face one
    cell inside (for zero-gradient outflow) and the sign of 'into the tank'."""

    component: np.ndarray  # 0 = u, 1 = v
    j: np.ndarray
    i: np.ndarray
    j_in: np.ndarray
    i_in: np.ndarray
    inward: np.ndarray  # +1 when a positive velocity enters the tank


def _segment_faces(grid: Grid, segments: tuple[Segment, ...], what: str) -> _WallFaces:
    n = grid.cells
    comp, js, is_, jin, iin, sign = [], [], [], [], [], []
    for seg in segments:
        for k in grid.segment_cells(seg):
            if seg.wall == "west":
                cell, face, inner, s, c = (k, 1), (k, 1), (k, 2), 1, 0
            elif seg.wall == "east":
                cell, face, inner, s, c = (k, n - 2), (k, n - 1), (k, n - 2), -1, 0
            elif seg.wall == "south":
                cell, face, inner, s, c = (1, k), (1, k), (2, k), 1, 1
            else:
                cell, face, inner, s, c = (n - 2, k), (n - 1, k), (n - 2, k), -1, 1
            if grid.solid[cell]:
                log.warning("%s on the %s wall at cell %d is blocked by an obstacle; skipped",
                            what, seg.wall, k)
                continue
            comp.append(c)
            js.append(face[0])
            is_.append(face[1])
            jin.append(inner[0])
            iin.append(inner[1])
            sign.append(s)
    arr = [np.asarray(x, dtype=np.int64) for x in (comp, js, is_, jin, iin)]
    return _WallFaces(*arr, np.asarray(sign, dtype=np.float64))


def _face_classes(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    solid = grid.solid
    ny, nx = solid.shape
    u_cls = np.full((ny, nx + 1), GHOST, dtype=np.int8)
    west, east = solid[:, :-1], solid[:, 1:]  # the cells either side of faces 1..nx-1
    inner = u_cls[:, 1:-1]
    inner[~west & ~east] = INTERIOR
    inner[west ^ east] = FIXED
    v_cls = np.full((ny + 1, nx), GHOST, dtype=np.int8)
    south, north = solid[:-1, :], solid[1:, :]
    inner = v_cls[1:-1, :]
    inner[~south & ~north] = INTERIOR
    inner[south ^ north] = FIXED
    return u_cls, v_cls


def pressure_laplacian(grid: Grid) -> tuple[sp.csr_matrix, np.ndarray]:
    """The graph Laplacian of the fluid cells (zero normal gradient at every solid face):
    ``(L psi)_c = sum over fluid neighbours (psi_n - psi_c)``, in units of dx^2.

    Returns the (n_fluid, n_fluid) matrix and the (ny, nx) map cell -> row (-1 for solid)."""
    fluid = grid.fluid
    index = np.full(fluid.shape, -1, dtype=np.int64)
    index[fluid] = np.arange(int(fluid.sum()))
    pairs = []
    horiz = fluid[:, :-1] & fluid[:, 1:]
    pairs.append((index[:, :-1][horiz], index[:, 1:][horiz]))
    vert = fluid[:-1, :] & fluid[1:, :]
    pairs.append((index[:-1, :][vert], index[1:, :][vert]))
    a = np.concatenate([p[0] for p in pairs])
    b = np.concatenate([p[1] for p in pairs])
    n = int(fluid.sum())
    ones = np.ones(a.size)
    offdiag = sp.coo_matrix((np.concatenate([ones, ones]), (np.concatenate([a, b]),
                                                            np.concatenate([b, a]))), (n, n))
    offdiag = offdiag.tocsr()
    degree = np.asarray(offdiag.sum(axis=1)).ravel()
    return (offdiag - sp.diags(degree)).tocsr(), index


# -- the solver ------------------------------------------------------------------------------

def reference_speed(grid: Grid, flow: Flow) -> float:
    """The largest prescribed speed [m/s]: lid, inflow, and the mean outflow speed."""
    n_in = sum(grid.segment_cells(s).size for s in flow.inlets)
    n_out = sum(grid.segment_cells(s).size for s in flow.outlets)
    in_speed = flow.inflow_speed if n_in else 0.0
    out_speed = in_speed * n_in / n_out if n_out else 0.0
    return max(abs(flow.lid_speed), in_speed, out_speed)


def stable_time_step(dx: float, nu: float, speed: float, cfl: float) -> float:
    """``cfl / ((|u| + |v|)/dx + 4 nu/dx^2)`` with |u| = |v| = ``speed``: the stability limit of
    explicit advection plus diffusion on the five-point stencil, times ``cfl`` (<= 1) [s]."""
    rate = 2.0 * speed / dx + 4.0 * nu / dx**2
    return cfl / rate


class NavierStokes:
    """The projection solver on ``grid`` with the parameters of a `params.Flow` section.

    Attributes: ``u`` (ny, nx+1) and ``v`` (ny+1, nx) face velocities [m/s], ``time`` [s since
    the start from rest], ``dt`` [s], ``steps``, ``nu`` [m^2/s], ``pressure`` (ny, nx) [Pa,
    relative]. ``step()`` advances one dt; ``advance(t)`` to solver time t exactly.
    """

    def __init__(self, grid: Grid, flow: Flow):
        self.grid = grid
        self.flow = flow
        self.nu = flow.mu / flow.rho
        self.dx = grid.dx
        ny, nx = grid.ny, grid.nx
        self.u_cls, self.v_cls = _face_classes(grid)
        self.u = np.zeros((ny, nx + 1))
        self.v = np.zeros((ny + 1, nx))
        # tangential wall speed seen by the ghost faces: the lid on the north wall
        self.u_wall = np.zeros_like(self.u)
        self.v_wall = np.zeros_like(self.v)
        if flow.lid_speed:
            self.u_wall[-1, :] = flow.lid_speed
            self.u[-1, :] = flow.lid_speed
        self.inlets = _segment_faces(grid, flow.inlets, "inlet")
        self.outlets = _segment_faces(grid, flow.outlets, "outlet")
        for faces, kind in ((self.inlets, FIXED), (self.outlets, OUTLET)):
            for c, j, i in zip(faces.component, faces.j, faces.i):
                (self.u_cls if c == 0 else self.v_cls)[j, i] = kind
        self._set_inlets()
        self.inflow_rate = float(flow.inflow_speed * self.inlets.j.size * self.dx)  # m^2/s
        if self.outlets.j.size == 0 and self.inflow_rate > 0:
            raise ValueError("flow.inlets need at least one outlet face for the water to leave")

        self.reference_speed = reference_speed(grid, flow)
        self.dt = stable_time_step(self.dx, self.nu, max(self.reference_speed, 1e-12),
                                   flow.cfl)
        self.time = 0.0
        self.steps = 0
        self._adv_u, self._adv_u_old, self._diff_u = (np.zeros_like(self.u) for _ in range(3))
        self._adv_v, self._adv_v_old, self._diff_v = (np.zeros_like(self.v) for _ in range(3))
        self._dt_old = 0.0  # 0: no previous step, the next one is forward Euler
        self._div = np.zeros((ny, nx))
        self.psi = np.zeros((ny, nx))
        self._psi_dt = self.dt
        self.residual = math.inf  # max |du/dt| L / U^2 of the last step (steady-state check)
        self._factorise()

    # -- pressure --------------------------------------------------------------------------
    def _factorise(self) -> None:
        lap, index = pressure_laplacian(self.grid)
        self._index = index
        n_comp, labels = csgraph.connected_components(lap, directed=False)
        pinned = np.array([np.flatnonzero(labels == k)[0] for k in range(n_comp)])
        keep = np.ones(lap.shape[0], dtype=bool)
        keep[pinned] = False
        self._keep = keep
        reduced = lap[keep][:, keep].tocsc()
        # positive definite after the sign flip: a symmetric fill-reducing ordering with
        # diagonal pivots gives less fill (and a faster solve) than the default COLAMD
        self._lu = spla.splu(-reduced, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                             options={"SymmetricMode": True})
        self._fluid = self.grid.fluid
        self._rows = index[self._fluid]  # row of each fluid cell, in ravel order

    def _project(self, dt: float) -> None:
        face_divergence(self.u, self.v, self.grid.solid, self.dx, self._div)
        rhs = self._div[self._fluid] * self.dx**2
        psi_rows = np.zeros(rhs.size)
        psi_rows[self._keep] = -self._lu.solve(rhs[self._keep])
        self.psi[self._fluid] = psi_rows
        subtract_gradient(self.u, self.v, self.psi, self.u_cls, self.v_cls, self.dx)
        self._psi_dt = dt

    @property
    def pressure(self) -> np.ndarray:
        """p [Pa] at cell centres from the last projection, mean 0 over the fluid; 0 in solid."""
        p = self.flow.rho * self.psi / self._psi_dt
        p[self._fluid] -= p[self._fluid].mean()
        p[~self._fluid] = 0.0
        return p

    # -- boundaries ------------------------------------------------------------------------
    def _set_inlets(self) -> None:
        f = self.inlets
        speed = self.flow.inflow_speed * f.inward
        self.u[f.j[f.component == 0], f.i[f.component == 0]] = speed[f.component == 0]
        self.v[f.j[f.component == 1], f.i[f.component == 1]] = speed[f.component == 1]

    def _face_values(self, j: np.ndarray, i: np.ndarray, is_u: np.ndarray) -> np.ndarray:
        out = np.empty(j.size)
        out[is_u] = self.u[j[is_u], i[is_u]]
        out[~is_u] = self.v[j[~is_u], i[~is_u]]
        return out

    def _set_outlets(self) -> None:
        f = self.outlets
        if f.j.size == 0:
            return
        is_u = f.component == 0
        inner = self._face_values(f.j_in, f.i_in, is_u)
        outward = np.maximum(-f.inward * inner, 0.0)  # zero gradient, no backflow
        total = outward.sum() * self.dx
        if total > 1e-12 * self.inflow_rate and total > 0:
            outward *= self.inflow_rate / total
        else:  # nothing flows towards the outlet yet: a uniform profile
            outward[:] = self.inflow_rate / (f.j.size * self.dx)
        value = -f.inward * outward
        self.u[f.j[is_u], f.i[is_u]] = value[is_u]
        self.v[f.j[~is_u], f.i[~is_u]] = value[~is_u]

    # -- time stepping ---------------------------------------------------------------------
    def _courant(self, dt: float) -> float:
        interior_u = self.u[self.u_cls != GHOST]
        interior_v = self.v[self.v_cls != GHOST]
        speed = np.abs(interior_u).max(initial=0.0) + np.abs(interior_v).max(initial=0.0)
        return dt * (speed / self.dx + 4.0 * self.nu / self.dx**2)

    def step(self, dt: float | None = None) -> None:
        """Advance one time step (default ``self.dt``)."""
        dt = self.dt if dt is None else float(dt)
        momentum_rhs(self.u, self.v, self.u_cls, self.u_wall, self.nu, self.dx, self._adv_u,
                     self._diff_u)
        momentum_rhs(self.v.T, self.u.T, self.v_cls.T, self.v_wall.T, self.nu, self.dx,
                     self._adv_v.T, self._diff_v.T)
        r = dt / self._dt_old if self._dt_old > 0 else 0.0
        if r > 2.0:
            r = 0.0
        u_old = self.u.copy()
        self.u += dt * ((1.0 + 0.5 * r) * self._adv_u - 0.5 * r * self._adv_u_old + self._diff_u)
        self.v += dt * ((1.0 + 0.5 * r) * self._adv_v - 0.5 * r * self._adv_v_old + self._diff_v)
        self._adv_u, self._adv_u_old = self._adv_u_old, self._adv_u
        self._adv_v, self._adv_v_old = self._adv_v_old, self._adv_v
        self._dt_old = dt
        self._set_outlets()
        self._project(dt)
        self.time += dt
        self.steps += 1
        scale = max(self.reference_speed, 1e-12)
        self.residual = float(np.abs(self.u - u_old).max()) / dt * self.grid.size / scale**2
        if not np.isfinite(self.residual):
            raise FloatingPointError(
                f"Navier-Stokes solution diverged at t = {self.time:.4g} s (dt = {dt:.4g} s); "
                f"lower flow.cfl (now {self.flow.cfl})")
        courant = self._courant(self.dt)
        if courant > self.flow.cfl * 1.0001:
            new_dt = 0.9 * self.dt * self.flow.cfl / courant
            log.info("flow faster than the reference speed: dt %.4g s -> %.4g s",
                     self.dt, new_dt)
            self.dt = new_dt

    def advance(self, t: float, callback=None) -> None:
        """Advance to solver time ``t`` exactly, in equal steps no longer than ``dt``;
        ``callback(solver)`` after each step (progress bars)."""
        remaining = t - self.time
        if remaining <= 1e-12 * max(1.0, abs(t)):
            return
        n = math.ceil(remaining / self.dt - 1e-9)
        h = remaining / n
        for k in range(n):
            self.step(h)
            if k == n - 1:
                self.time = t
            if callback is not None:
                callback(self)

    def run_to_steady(self, tol: float, max_time: float) -> bool:
        """Step until the residual max |du/dt| L / U^2 < ``tol`` or ``max_time``; True if
        steady."""
        while self.time < max_time:
            self.step()
            if self.residual < tol:
                return True
        return False

    # -- diagnostics -----------------------------------------------------------------------
    def divergence(self) -> np.ndarray:
        """div U at cell centres, (ny, nx) [1/s]; 0 in solid cells."""
        out = np.zeros(self.grid.solid.shape)
        face_divergence(self.u, self.v, self.grid.solid, self.dx, out)
        return out

    def outflow_rate(self) -> float:
        """Volume flux out through the outlets per unit depth [m^2/s]."""
        f = self.outlets
        vel = self._face_values(f.j, f.i, f.component == 0)
        return float(np.sum(-f.inward * vel) * self.dx)

    def snapshot(self, time_offset: float = 0.0) -> FlowSnapshot:
        """The current flow as a derived `FlowSnapshot` at time ``self.time - time_offset``."""
        return FlowSnapshot(self.time - time_offset, self.u.copy(), self.v.copy()).derive(
            self.grid)
