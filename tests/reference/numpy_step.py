"""The full model step written in plain vectorised NumPy (+ scipy's KD-tree for pairs).

Two uses: the baseline the compiled step is measured against (benchmarks), and an
independent second implementation of the drift that the tests compare with the numba kernel
(tests/test_reference_drift.py). It follows MODEL.md directly, array by array, and shares no
code with the package except the packed parameter indices and the grid geometry.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from jelly_sim_node.physics import model as m

CORE_FRACTION = 0.1
COINCIDENT = 1e-9


def _response(p1, p2, s):
    a = p1 * (s - p2)
    return np.where(a < -20.0, 0.0, 1.0 / (1.0 + np.exp(-2.0 * np.maximum(a, -20.0))))


def _corners(x, y, dx, nx, ny):
    fx, fy = x / dx - 0.5, y / dx - 0.5
    i0, j0 = np.floor(fx).astype(int), np.floor(fy).astype(int)
    wx, wy = fx - i0, fy - j0
    lo_x, hi_x, lo_y, hi_y = i0 < 0, i0 > nx - 2, j0 < 0, j0 > ny - 2
    i0 = np.clip(i0, 0, nx - 2)
    j0 = np.clip(j0, 0, ny - 2)
    wx = np.where(lo_x, 0.0, np.where(hi_x, 1.0, wx))
    wy = np.where(lo_y, 0.0, np.where(hi_y, 1.0, wy))
    return i0, j0, wx, wy


def _face(face, x, y, dx, ox, oy):
    ny, nx = face.shape
    fx, fy = x / dx - ox, y / dx - oy
    i0 = np.clip(np.floor(fx).astype(int), 0, nx - 2)
    j0 = np.clip(np.floor(fy).astype(int), 0, ny - 2)
    wx = np.clip(fx - i0, 0, 1)
    wy = np.clip(fy - j0, 0, 1)
    return ((1 - wx) * (1 - wy) * face[j0, i0] + wx * (1 - wy) * face[j0, i0 + 1]
            + (1 - wx) * wy * face[j0 + 1, i0] + wx * wy * face[j0 + 1, i0 + 1])


def _turn(sin_t, cos_t, gx, gy):
    norm = np.hypot(gx, gy)
    return np.where(norm > 0, (sin_t * gx - cos_t * gy) / np.where(norm > 0, norm, 1.0), 0.0)


def drift(state, p, solid, dx, tracer, tgx, tgy, flow=None):
    """d(state)/dt, (5, N). ``flow``: None or (u, v, absc, gcx, gcy) at the stage time."""
    x, y, theta, noise, bell = state
    ny, nx = solid.shape
    sin_t, cos_t = np.sin(theta), np.cos(theta)
    i0, j0, wx, wy = _corners(x, y, dx, nx, ny)
    s00, s10 = solid[j0, i0], solid[j0, i0 + 1]
    s01, s11 = solid[j0 + 1, i0], solid[j0 + 1, i0 + 1]
    w = np.stack([(1 - wx) * (1 - wy) * ~s00, wx * (1 - wy) * ~s10,
                  (1 - wx) * wy * ~s01, wx * wy * ~s11])
    total = w.sum(axis=0)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)

    def interp(f):
        return w[0] * f[j0, i0] + w[1] * f[j0, i0 + 1] + w[2] * f[j0 + 1, i0] + w[3] * f[j0 + 1, i0 + 1]

    turn = noise.copy()
    ux = uy = np.zeros_like(x)
    if flow is not None:
        u, v, absc, gcx, gcy = flow
        ux, uy = _face(u, x, y, dx, 0.0, 0.5), _face(v, x, y, dx, 0.5, 0.0)
    speed_u = np.hypot(ux, uy)
    if p[m.P_EPS_U0] > 0:
        turn += p[m.P_EPS_U0] * _response(p[m.P_S_U1], p[m.P_S_U2], speed_u) * _turn(
            sin_t, cos_t, ux, uy)
    if flow is not None and p[m.P_EPS_C0] > 0:
        turn += p[m.P_EPS_C0] * _response(p[m.P_S_C1], p[m.P_S_C2], interp(absc)) * _turn(
            sin_t, cos_t, interp(gcx), interp(gcy))
    if p[m.P_EPS_PHI0] > 0:
        phi = interp(tracer)
        s1, s2 = p[m.P_S_PHI1], p[m.P_S_PHI2]
        eps = p[m.P_EPS_PHI0] * _response(s1, s2, phi) * _response(s1, s2 - 1, -phi)
        turn -= eps * _turn(sin_t, cos_t, interp(tgx), interp(tgy))
    b0, b1, b2, b3 = (s.astype(float) for s in (s11, s10, s00, s01))
    delta_n = np.pi * (b0 / 4 - b1 / 4 + b2 * 5 / 4 - b3 * 5 / 4 + b0 * b3 * 1.5
                       - b1 * b2 * 1.5 - b2 * b3)
    near = (b0 + b1 + b2 + b3) > 0
    turn += np.where(near, p[m.P_WALL_TURNING] * np.sin(theta - delta_n), 0.0)

    speed = (p[m.P_V0] + p[m.P_V1] * speed_u / (p[m.P_V2] + speed_u)) * np.exp(
        p[m.P_JV] * (np.cos(bell) - 1.0))
    rep_x, rep_y = _repulsion(x, y, p[m.P_RI])
    out = np.empty_like(state)
    out[0] = ux + speed * cos_t + rep_x
    out[1] = uy + speed * sin_t + rep_y
    out[2] = turn
    out[3] = -p[m.P_LAMBDA] * noise
    out[4] = p[m.P_OMEGA]
    return out


def _repulsion(x, y, radius):
    n = x.size
    pts = np.column_stack([x, y])
    pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")
    fx, fy = np.zeros(n), np.zeros(n)
    if pairs.size == 0:
        return fx, fy
    a, b = pairs[:, 0], pairs[:, 1]
    dx, dy = x[b] - x[a], y[b] - y[a]
    r = np.hypot(dx, dy)
    inside = r < radius
    a, b, dx, dy, r = a[inside], b[inside], dx[inside], dy[inside], r[inside]
    f = np.where(r > COINCIDENT, (1 - radius / np.maximum(r, CORE_FRACTION * radius))
                 / np.where(r > COINCIDENT, r, 1.0), 0.0)
    count = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    # I(x_k, x_j) on j points along d = x_k - x_j: agent a gets +f d, agent b gets -f d.
    fx += np.bincount(a, f * dx, n) - np.bincount(b, f * dx, n)
    fy += np.bincount(a, f * dy, n) - np.bincount(b, f * dy, n)
    has = count > 0
    return np.where(has, fx / np.maximum(count, 1), 0.0), np.where(has, fy / np.maximum(count, 1), 0.0)


def _reset(old, new, solid, dx, size):
    def bad(x, y):
        out = ~((x >= 0) & (x < size) & (y >= 0) & (y < size))
        i = np.clip((x / dx).astype(int), 0, solid.shape[1] - 1)
        j = np.clip((y / dx).astype(int), 0, solid.shape[0] - 1)
        return out | solid[j, i]

    hit = bad(new[0], new[1])
    keep_x = hit & ~bad(new[0], old[1])
    keep_y = hit & ~keep_x & ~bad(old[0], new[1])
    revert = hit & ~keep_x & ~keep_y
    new[1] = np.where(keep_x | revert, old[1], new[1])
    new[0] = np.where(keep_y | revert, old[0], new[0])


def _gradient(f, solid, dx):
    fluid = ~solid
    pad = np.pad(fluid, 1)
    fp = np.pad(f, 1)
    gx = np.zeros_like(f)
    gy = np.zeros_like(f)
    for g, (a, b, fa, fb) in ((gx, (pad[1:-1, 2:], pad[1:-1, :-2], fp[1:-1, 2:], fp[1:-1, :-2])),
                              (gy, (pad[2:, 1:-1], pad[:-2, 1:-1], fp[2:, 1:-1], fp[:-2, 1:-1]))):
        g[:] = np.where(a & b, (fa - fb) / (2 * dx),
                        np.where(a, (fa - f) / dx, np.where(b, (f - fb) / dx, 0.0)))
        g[solid] = 0.0
    return gx, gy


def _deposit(x, y, solid, dx, r_s, c_phi, cutoff):
    """Each closure's C_phi over the fluid cell centres within cutoff R_s, weighted by the
    Gaussian and renormalised; all of it into the nearest fluid cell when none lies within."""
    ny, nx = solid.shape
    cx = (np.arange(nx) + 0.5) * dx
    cy = (np.arange(ny) + 0.5) * dx
    d2 = (cx[None, None, :] - x[:, None, None]) ** 2 + (cy[None, :, None] - y[:, None, None]) ** 2
    k = np.exp(-d2 / r_s**2) * (d2 <= (cutoff * r_s) ** 2) * ~solid
    for closure in np.flatnonzero(k.sum(axis=(1, 2)) == 0):
        nearest = np.argmin(np.where(solid, np.inf, d2[closure]))
        k[closure].flat[nearest] = 1.0
    k /= k.sum(axis=(1, 2), keepdims=True) * dx * dx
    return c_phi * k.sum(axis=0)


_WORD = np.uint64(0xFFFFFFFF)


def heading_noise(key, step, n):
    """The standard normals of the agents 0 ... n - 1 at step ``step``, as MODEL.md's run
    draws them (jelly_sim_node.physics.philox, written again here from Random123's Philox4x32-10
    and Box-Muller): block (agent, row 0, step // 2) of the seed's key; cosine at even steps,
    sine at odd ones."""
    pair = np.uint64(step // 2)
    c0 = np.arange(n, dtype=np.uint64)
    c1 = np.zeros(n, np.uint64)
    c2 = np.full(n, pair & _WORD)
    c3 = np.full(n, pair >> np.uint64(32))
    k0, k1 = np.uint64(key[0]), np.uint64(key[1])
    for _ in range(10):
        p0 = np.uint64(0xD2511F53) * c0
        p1 = np.uint64(0xCD9E8D57) * c2
        c0, c1, c2, c3 = ((p1 >> np.uint64(32)) ^ c1 ^ k0, p1 & _WORD,
                          (p0 >> np.uint64(32)) ^ c3 ^ k1, p0 & _WORD)
        k0 = (k0 + np.uint64(0x9E3779B9)) & _WORD
        k1 = (k1 + np.uint64(0xBB67AE85)) & _WORD
    top52 = np.float64(2.0**-52)
    u1 = 1.0 - (((c0 << np.uint64(32)) | c1) >> np.uint64(12)).astype(np.float64) * top52
    u2 = (((c2 << np.uint64(32)) | c3) >> np.uint64(12)).astype(np.float64) * top52
    angle = 2.0 * np.pi * u2
    return np.sqrt(-2.0 * np.log(u1)) * (np.cos(angle) if step % 2 == 0 else np.sin(angle))


def _transport(phi, solid, d_phi, decay, dx, dt):
    fluid = ~solid
    fx = np.zeros((phi.shape[0], phi.shape[1] + 1))
    fy = np.zeros((phi.shape[0] + 1, phi.shape[1]))
    both_x = fluid[:, 1:] & fluid[:, :-1]
    fx[:, 1:-1] = np.where(both_x, -d_phi / dx * (phi[:, 1:] - phi[:, :-1]), 0.0)
    both_y = fluid[1:] & fluid[:-1]
    fy[1:-1] = np.where(both_y, -d_phi / dx * (phi[1:] - phi[:-1]), 0.0)
    change = dt / dx * (fx[:, :-1] - fx[:, 1:] + fy[:-1] - fy[1:])
    return np.where(solid, phi, (phi + change) * decay)


class NumpyStepper:
    """Quiescent full step (all agent terms, deposition, diffusion, sink) in NumPy."""

    def __init__(self, sim):
        self.sim = sim

    def step(self):
        s, g, cfg = self.sim, self.sim.grid, self.sim.cfg
        dt, p, tr = s.dt, s.params, cfg.tracer
        state = s.state
        dw = (heading_noise(s.coefficients.noise_key, s.step_count, state.shape[1])
              * np.sqrt(2 * cfg.noise.d_theta * dt))
        f0 = drift(state, p, g.solid, g.dx, s.tracer, s.tracer_gx, s.tracer_gy)
        pred = state + f0 * dt
        pred[3] += dw
        _reset(state, pred, g.solid, g.dx, g.size)
        f1 = drift(pred, p, g.solid, g.dx, s.tracer, s.tracer_gx, s.tracer_gy)
        new = state + 0.5 * (f0 + f1) * dt
        new[3] += dw
        _reset(state, new, g.solid, g.dx, g.size)
        closing = new[4] >= 2 * np.pi
        new[4] = np.where(closing, new[4] - 2 * np.pi, new[4])
        new[2] = np.angle(np.exp(1j * new[2]))
        if closing.any() and tr.c_phi > 0:
            src = _deposit(new[0, closing], new[1, closing], g.solid, g.dx, tr.r_s, tr.c_phi,
                           tr.deposit_cutoff)
            sat = 1.0 - s.tracer - src <= 0
            s.tracer[:] = np.where(src != 0, np.where(sat, s.tracer + tr.c_phi * (1 - s.tracer),
                                                      s.tracer + src), s.tracer)
        s.tracer[:] = _transport(s.tracer, g.solid, tr.d_phi, np.exp(-tr.gamma * dt), g.dx, dt)
        s.tracer_gx[:], s.tracer_gy[:] = _gradient(s.tracer, g.solid, g.dx)
        s.state[:] = new
        s.step_count += 1
