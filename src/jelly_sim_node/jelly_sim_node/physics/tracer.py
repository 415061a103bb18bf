"""The signalling tracer phi (MODEL.md "Tracer"): deposition at bell closures, then conservative
finite-volume transport

    dphi/dt + U . grad phi = D_phi lap phi + C_phi Coupling - Gamma phi

on the cell centres of the grid, with no flux through walls. Face fluxes are antisymmetric, so
with U = 0 and Gamma = 0 the total tracer changes only by what is deposited (to round-off).
"""

from __future__ import annotations

import math

import numba as nb

from jelly_sim_node.physics.elementary import FMA, exp


@nb.njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _gaussian_1d(lo, count, dx, centre, inv_r, out):
    """exp(-((c + 1/2) dx - centre)^2 / R_s^2) of the cells c = lo ... lo + count - 1 into
    ``out``."""
    for a in range(count):
        d = ((lo + a + 0.5) * dx - centre) * inv_r
        out[a] = exp(-d * d)


@nb.njit(cache=True, error_model="numpy", fastmath=FMA)
def deposit(x, y, dx, r_s, reach, c_phi, solid, source, wx, wy):
    """Add one bell closure at (x, y) to ``source`` (ny, nx): each fluid cell centre within
    ``reach`` (the cut, `tracer.deposit_cutoff` R_s) gains C_phi K,
    K = exp(-|x_c - x|^2 / R_s^2) / (pi R_s^2) renormalised over those cells so that
    sum K dx^2 = 1 (no tracer goes into walls); when no fluid cell centre lies within the cut,
    the nearest fluid cell takes it all. ``wx`` (nx,), ``wy`` (ny,) are scratch.

    The kernel is separable, exp(-(a^2 + b^2)/R^2) = exp(-a^2/R^2) exp(-b^2/R^2), so each
    cell's weight is wy[b] wx[a] masked by the disk and the walls (loops with a select and no
    branch, which LLVM compiles to SIMD)."""
    ny, nx = solid.shape
    i_lo = max(math.floor((x - reach) / dx), 0)
    i_hi = min(math.floor((x + reach) / dx), nx - 1)
    j_lo = max(math.floor((y - reach) / dx), 0)
    j_hi = min(math.floor((y + reach) / dx), ny - 1)
    width = i_hi - i_lo + 1
    height = j_hi - j_lo + 1
    inv_r = 1.0 / r_s
    _gaussian_1d(i_lo, width, dx, x, inv_r, wx)
    _gaussian_1d(j_lo, height, dx, y, inv_r, wy)
    reach2 = reach * reach
    total = 0.0
    for b in range(height):
        ry = (j_lo + b + 0.5) * dx - y
        ry2 = ry * ry
        walls = solid[j_lo + b]
        row = 0.0
        for a in range(width):
            rx = (i_lo + a + 0.5) * dx - x
            inside = rx * rx + ry2 <= reach2 and not walls[i_lo + a]
            row += wx[a] if inside else 0.0
        total += wy[b] * row
    if total <= 0.0:
        _deposit_nearest(x, y, dx, c_phi, solid, source)
        return
    scale = c_phi / (total * dx * dx)
    for b in range(height):
        ry = (j_lo + b + 0.5) * dx - y
        ry2 = ry * ry
        weight = scale * wy[b]
        walls = solid[j_lo + b]
        out = source[j_lo + b]
        for a in range(width):
            rx = (i_lo + a + 0.5) * dx - x
            inside = rx * rx + ry2 <= reach2 and not walls[i_lo + a]
            out[i_lo + a] += weight * wx[a] if inside else 0.0


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _deposit_nearest(x, y, dx, c_phi, solid, source):
    """The whole closure C_phi / dx^2 into the fluid cell whose centre is nearest (x, y),
    searched in square rings around the agent's cell until a ring lies wholly beyond the best
    distance."""
    ny, nx = solid.shape
    ci = min(max(math.floor(x / dx), 0), nx - 1)
    cj = min(max(math.floor(y / dx), 0), ny - 1)
    best = math.inf
    best_i = -1
    best_j = -1
    for ring in range(max(nx, ny)):
        if best_i >= 0 and (ring - 1) * dx > math.sqrt(best):
            break
        for j in range(max(cj - ring, 0), min(cj + ring, ny - 1) + 1):
            step = 1 if abs(j - cj) == ring else 2 * ring
            for i in range(ci - ring, ci + ring + 1, max(step, 1)):
                if i < 0 or i >= nx or solid[j, i]:
                    continue
                rx = (i + 0.5) * dx - x
                ry = (j + 0.5) * dx - y
                d2 = rx * rx + ry * ry
                if d2 < best:
                    best, best_i, best_j = d2, i, j
    if best_i >= 0:
        source[best_j, best_i] += c_phi / (dx * dx)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def apply_source(tracer, source, c_phi):
    """Coupling with saturation (Appendix B): a cell gains C_phi c where phi + C_phi c <= 1,
    else C_phi (1 - phi), so phi never exceeds 1. ``source`` holds C_phi c and is cleared.

    One branch-free pass over all cells (SIMD): a cell without deposit (c = 0) gains exactly
    0 either way, as 0 <= phi <= 1."""
    phi = tracer.ravel()
    gain = source.ravel()
    for k in range(phi.size):
        p = phi[k]
        s = gain[k]
        phi[k] = p + s if 1.0 - p - s > 0.0 else p + c_phi * (1.0 - p)
        gain[k] = 0.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def _limited_face_value(up2, up, down, up2_ok, down_ok):
    """Upwind value at a face, second order with the van Leer limiter where the stencil is
    fluid (TVD: no new extrema, so 0 <= phi <= 1 is kept); first order next to walls."""
    if not (up2_ok and down_ok):
        return up
    dd = down - up
    du = up - up2
    if dd * du <= 0.0:
        return up
    r = du / dd
    return up + 0.5 * dd * (2.0 * r / (1.0 + r))


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def transport(tracer, solid, u, v, has_flow, d_phi, decay, dx, dt, flux_x, flux_y):
    """One explicit finite-volume step of advection (face velocities u, v), diffusion and the
    sink (``decay`` = exp(-Gamma dt), applied exactly). No diffusive flux through a face with a
    solid cell; advective flux through such a face only where the face velocity is non-zero
    (inlets carry phi = 0 in, outlets carry the interior phi out). flux_x (ny, nx+1) and
    flux_y (ny+1, nx) are scratch. The whole grid: `transport_fluxes`, then
    `transport_update`, which threads may share out by rows."""
    ny = tracer.shape[0]
    transport_fluxes(tracer, solid, u, v, has_flow, d_phi, dx, flux_x, flux_y, 0, ny)
    transport_update(tracer, solid, flux_x, flux_y, decay, dx, dt, 0, ny)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def transport_fluxes(tracer, solid, u, v, has_flow, d_phi, dx, flux_x, flux_y, lo, hi):
    """The face fluxes of `transport` for cell rows [lo, hi): their x faces and the y faces
    on their south side (the north wall's face row with the last rows). The diffusive fluxes
    are branch-free loops along rows (SIMD); the advective fluxes, with their upwind choices,
    are added in loops of their own."""
    ny, nx = tracer.shape
    k = d_phi / dx
    for j in range(lo, hi):  # face i + 1 joins cells i and i + 1
        phi, wall, face = tracer[j], solid[j], flux_x[j]
        face[0] = 0.0
        face[nx] = 0.0
        for i in range(nx - 1):
            f = -k * (phi[i + 1] - phi[i])
            face[i + 1] = 0.0 if wall[i] | wall[i + 1] else f
    if lo == 0:
        flux_y[0, :] = 0.0
    if hi == ny:
        flux_y[ny, :] = 0.0
    for j in range(max(lo, 1), hi):  # face row j joins cell rows j - 1 and j
        south, north = tracer[j - 1], tracer[j]
        wall_s, wall_n, face = solid[j - 1], solid[j], flux_y[j]
        for i in range(nx):
            f = -k * (north[i] - south[i])
            face[i] = 0.0 if wall_s[i] | wall_n[i] else f
    if has_flow:
        _add_advection(tracer, solid, u, v, flux_x, flux_y, lo, hi)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def transport_update(tracer, solid, flux_x, flux_y, decay, dx, dt, lo, hi):
    """Cell rows [lo, hi) of `transport` from the fluxes of every row (SIMD row loops)."""
    c = dt / dx
    for j in range(lo, hi):
        phi, wall = tracer[j], solid[j]
        west_east, south, north = flux_x[j], flux_y[j], flux_y[j + 1]
        for i in range(phi.shape[0]):
            change = c * (west_east[i] - west_east[i + 1] + south[i] - north[i])
            phi[i] = phi[i] if wall[i] else (phi[i] + change) * decay


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _add_advection(tracer, solid, u, v, flux_x, flux_y, lo, hi):
    """The upwind advective fluxes of `transport_fluxes` for cell rows [lo, hi), added to
    ``flux_x``, ``flux_y``, one row of faces at a time, each face without a branch on the
    flow's direction (`_add_upwind`)."""
    ny, nx = tracer.shape
    for j in range(lo, hi):  # face i joins cells i - 1 and i
        phi, wall, vel, face = tracer[j], solid[j], u[j], flux_x[j]
        for i in range(1, nx):
            back, ahead = max(i - 2, 0), min(i + 1, nx - 1)  # clamped: read, never used
            face[i] = _add_upwind(face[i], vel[i], phi[back], phi[i - 1], phi[i], phi[ahead],
                                  (i >= 2) & ~wall[back], ~wall[i - 1], ~wall[i],
                                  (i + 1 < nx) & ~wall[ahead])
    for j in range(max(lo, 1), hi):  # face row j joins cell rows j - 1 and j
        back, ahead = max(j - 2, 0), min(j + 1, ny - 1)
        has_back, has_ahead = j >= 2, j + 1 < ny
        phi_b, phi_s, phi_n, phi_a = tracer[back], tracer[j - 1], tracer[j], tracer[ahead]
        wall_b, wall_s, wall_n, wall_a = solid[back], solid[j - 1], solid[j], solid[ahead]
        vel, face = v[j], flux_y[j]
        for i in range(nx):
            face[i] = _add_upwind(face[i], vel[i], phi_b[i], phi_s[i], phi_n[i], phi_a[i],
                                  has_back & ~wall_b[i], ~wall_s[i], ~wall_n[i],
                                  has_ahead & ~wall_a[i])


@nb.njit(cache=True, error_model="numpy", inline="always")
def _add_upwind(flux, vel, phi_back, phi_minus, phi_plus, phi_ahead, fluid_back, fluid_minus,
                fluid_plus, fluid_ahead):
    """``flux`` plus the advective flux through a face between cells minus and plus (back
    and ahead the cells beyond them), by velocity ``vel`` (positive from minus to plus);
    nothing added where the upwind cell is solid or ``vel`` is 0. Both directions are
    evaluated and one chosen, without a branch."""
    forward = _limited_face_value(phi_back, phi_minus, phi_plus, fluid_back, fluid_plus)
    backward = _limited_face_value(phi_ahead, phi_plus, phi_minus, fluid_ahead, fluid_minus)
    if vel > 0.0 and fluid_minus:
        return flux + vel * forward
    if vel < 0.0 and fluid_plus:
        return flux + vel * backward
    return flux
