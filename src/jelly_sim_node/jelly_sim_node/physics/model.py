"""The ABP-jellyfish equations (MODEL.md "Agents"): the drift of every agent variable.

Agent state is one array ``state`` of shape (5, N), rows:
    X = 0: x [m], Y = 1: y [m], THETA = 2: heading theta [rad],
    NOISE = 3: angular noise L [rad/s], BELL = 4: bell phase varphi [rad].
`drift` evaluates d(state)/dt of x, y and theta; that of L and varphi is affine, -lambda L
and Omega (`affine`), which the integrator evaluates itself. The noise enters only L,
additively, with amplitude sqrt(2 D_theta) (`diffusion`). The integrator (integrator.py)
knows none of this.

Each term is a small kernel: swimming speed, repulsion, flow responses, tracer response and
wall turning; `drift` sums them, the repulsion (a sum over the Verlet list's pairs, the one
term that is not an agent's own) evaluated for the whole swarm first. Parameters arrive packed in a float64 vector (`pack`).

Kernels compile with numba's numpy error model: every division that can meet a zero is
guarded in the code, and the per-division Python checks would cost a third of the drift.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from jelly_sim_node.params import Config
from jelly_sim_node.physics import elementary
from jelly_sim_node.physics.grid import (
    cell_index,
    corner_weights,
    face_bilinear,
    fluid_weights,
    weighted,
)

X, Y, THETA, NOISE, BELL = 0, 1, 2, 3, 4
N_VARS = 5
N_DRIFT_ROWS = 3  # rows X, Y, THETA: those `drift` evaluates

# Indices into the packed parameter vector.
(P_V0, P_V1, P_V2, P_JV, P_OMEGA, P_RI, P_LAMBDA, P_EPS_U0, P_S_U1, P_S_U2, P_EPS_C0,
 P_S_C1, P_S_C2, P_EPS_PHI0, P_S_PHI1, P_S_PHI2, P_WALL_TURNING) = range(17)
N_PARAMS = 17

# Pairs closer than this have no defined direction and exert no force on each other (their
# headings differ, so swimming separates them within a few steps); they still count in N^a.
COINCIDENT_DISTANCE = 1e-9  # m
# Below CORE_FRACTION * R_i the repulsion stops growing: I = d_hat (1 - R_i/|d|) diverges at
# contact, and an uncapped kick would throw an agent metres in one step of dt = 0.01 s. The cap
# (9 m/s at R_i = 0.15 m, i.e. at most 9 cm per step) only acts at overlaps of bells (< 1.5 cm)
# that the dynamics reaches only through noise.
CORE_FRACTION = 0.1


def pack(cfg: Config) -> np.ndarray:
    """The model parameters of a config as the float64 vector the kernels read."""
    p = np.zeros(N_PARAMS)
    p[P_V0], p[P_V1], p[P_V2], p[P_JV] = (cfg.swimming.v0, cfg.swimming.v1, cfg.swimming.v2,
                                          cfg.swimming.jv)
    p[P_OMEGA] = cfg.bell.omega
    p[P_RI] = cfg.repulsion.interaction_radius
    p[P_LAMBDA] = cfg.noise.lambda_theta
    p[P_EPS_U0], p[P_S_U1], p[P_S_U2] = (cfg.counter_current.eps_u0, cfg.counter_current.s_u1,
                                         cfg.counter_current.s_u2)
    p[P_EPS_C0], p[P_S_C1], p[P_S_C2] = (cfg.turbulence.eps_c0, cfg.turbulence.s_c1,
                                         cfg.turbulence.s_c2)
    p[P_EPS_PHI0], p[P_S_PHI1], p[P_S_PHI2] = (cfg.signaling.eps_phi0, cfg.signaling.s_phi1,
                                               cfg.signaling.s_phi2)
    p[P_WALL_TURNING] = cfg.walls.turning_rate
    return p


def diffusion(cfg: Config) -> np.ndarray:
    """Additive noise amplitude per state row: only L is driven, by sqrt(2 D_theta) dW."""
    g = np.zeros(N_VARS)
    g[NOISE] = math.sqrt(2.0 * cfg.noise.d_theta)
    return g


def affine(p: np.ndarray) -> np.ndarray:
    """The drift of the rows after N_DRIFT_ROWS as a X + b, [a; b] (2, N_VARS), from the
    packed parameters: the Ornstein-Uhlenbeck relaxation -lambda L of the heading noise and
    the bell's steady Omega."""
    a_b = np.zeros((2, N_VARS))
    a_b[0, NOISE] = -p[P_LAMBDA]
    a_b[1, BELL] = p[P_OMEGA]
    return a_b


# -- terms -------------------------------------------------------------------------------------

@nb.njit(cache=True, error_model="numpy", inline="always")
def response(p1, p2, s):
    """T(p1, p2, s) = (1 + tanh(p1 (s - p2))) / 2: a smooth on-off switch at s = p2."""
    return _logistic(p1 * (s - p2))


# Beyond |a| = RESPONSE_EDGE the response is exactly 0 or 1 (`_logistic`).
RESPONSE_EDGE = 20.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def _logistic(a):
    """(1 + tanh a) / 2, evaluated as the equal logistic 1 / (1 + exp(-2 a)): half the cost of
    tanh and accurate where it is tiny (1 + tanh loses all digits there). Below 4e-18 it is 0
    (such a torque changes no bit of a heading of order 1 in a step) and above 1 - 4e-18 it
    is 1 (what the division rounds to). Branch-free, so that the loop over agents vectorises."""
    t = 1.0 / (1.0 + elementary.exp(-2.0 * min(max(a, -RESPONSE_EDGE), RESPONSE_EDGE)))
    if a < -RESPONSE_EDGE:
        t = 0.0
    if a > RESPONSE_EDGE:
        t = 1.0
    return t


@nb.njit(cache=True, error_model="numpy", inline="always")
def bell_pulse(bell_phase, jv):
    """beta(varphi) = exp(J_v (cos varphi - 1)): 1 with the bell closed, small when open."""
    return elementary.exp(jv * (elementary.sincos(bell_phase)[1] - 1.0))


@nb.njit(cache=True, error_model="numpy", fastmath=elementary.FMA)
def bell_pulses(bell_phase, jv, out):
    """`bell_pulse` of every agent into ``out`` (a vectorised loop)."""
    for j in range(bell_phase.shape[0]):
        out[j] = bell_pulse(bell_phase[j], jv)


@nb.njit(cache=True, error_model="numpy", inline="always")
def swimming_speed(pulse, flow_speed, p):
    """V = (V0 + V1 |U| / (V2 + |U|)) beta(varphi), with ``pulse`` = beta(varphi)."""
    return (p[P_V0] + p[P_V1] * flow_speed / (p[P_V2] + flow_speed)) * pulse


@nb.njit(cache=True, error_model="numpy", inline="always")
def turn_toward(sin_theta, cos_theta, gx, gy):
    """sin(theta - arg(g)) without atan2; a zero vector gives no torque."""
    norm = math.sqrt(gx * gx + gy * gy)
    return (sin_theta * gx - cos_theta * gy) / norm if norm > 0.0 else 0.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def tracer_edges(phi, p):
    """The arguments of the window's two responses: T(S1, S2, phi) rises at S2 and
    T(S1, S2 - 1, -phi) falls at 1 - S2; returned (nearer edge, farther edge)."""
    s1, s2 = p[P_S_PHI1], p[P_S_PHI2]
    rising = s1 * (phi - s2)
    falling = s1 * (-phi - (s2 - 1.0))
    return min(rising, falling), max(rising, falling)


@nb.njit(cache=True, error_model="numpy", inline="always")
def tracer_edges_apart(p):
    """True if the tracer window is wider than its edges (S1 (1 - 2 S2) > 2 RESPONSE_EDGE + 1,
    as for every value the paper uses): then at most one edge is off its plateau at any phi,
    and the farther edge's response is exactly 1."""
    return p[P_S_PHI1] * (1.0 - 2.0 * p[P_S_PHI2]) > 2.0 * RESPONSE_EDGE + 1.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def tracer_response(phi, far_edge, p):
    """eps_phi = eps_phi0 T(S1, S2, phi) T(S1, S2 - 1, -phi): on for S2 < phi < 1 - S2.

    ``far_edge`` is the response of the farther edge (`tracer_edges`): 1 where the edges are
    apart (`tracer_edges_apart`), so that one exponential and one division serve most runs."""
    return p[P_EPS_PHI0] * _logistic(tracer_edges(phi, p)[0]) * far_edge


def _wall_directions() -> np.ndarray:
    """delta_n of Appendix A for each corner mask (grid.corner_masks: bit 0 SW, 1 SE, 2 NW,
    3 NE solid). B0 = north-east, B1 = south-east, B2 = south-west, B3 = north-west (MODEL.md);
    delta_n points toward the solid corners. Mask 0 (no wall) is unused."""
    out = np.zeros(16)
    for mask in range(16):
        b2, b1, b3, b0 = ((mask >> bit) & 1 for bit in range(4))
        out[mask] = math.pi * (b0 / 4 - b1 / 4 + b2 * 5 / 4 - b3 * 5 / 4
                               + b0 * b3 * 1.5 - b1 * b2 * 1.5 - b2 * b3)
    return out


# The wall torque kappa B sin(theta - delta_n) = kappa (sin(theta) WALL_COS - cos(theta)
# WALL_SIN), with WALL_COS = B cos(delta_n), WALL_SIN = B sin(delta_n) per corner mask (B = 1 if
# any corner is solid: MODEL.md's decision; the paper's polynomial differs only when all four
# are solid) and kappa = walls.turning_rate (pi in the paper). A table lookup and products
# instead of a branch and a sine keep the agent loop SIMD.
_DELTA_N = _wall_directions()
_B = np.where(np.arange(16) > 0, 1.0, 0.0)
WALL_COS = _B * np.cos(_DELTA_N)
WALL_SIN = _B * np.sin(_DELTA_N)


@nb.njit(cache=True, error_model="numpy", fastmath=elementary.FMA)
def repulsion(x, y, radius, pairs, count, members, work):
    """(1/N^a) sum_k I(x_k, x_j), I = d_hat (1 - R_i/|d|), d = x_k - x_j, over |d| < R_i, of
    every agent j into ``work[0]``, ``work[1]`` (x, y); ``work`` is (REPULSION_ROWS, N).

    The Verlet list (neighbors.py: ``pairs`` of members, ``count``, ``members``) holds each
    pair once: its term is added to one agent and subtracted from the other (I is odd in d),
    half the work of a per-agent sum. In a sparse swarm (a few dozen members of 1024) the
    sums run over compact copies of the members' positions, so counts and divisions visit
    the members only; in a crowded one every agent is a member, numbered as stored, and the
    sums run on the agents' own arrays, without copies. Either way in list order, so runs
    stay bit-reproducible."""
    rep_x, rep_y, n_close = work[0], work[1], work[6]
    rep_x[:] = 0.0
    rep_y[:] = 0.0
    n = x.shape[0]
    if count[1] == n:
        n_close[:] = 0.0
        _pair_sums(x, y, radius, pairs, count[0], rep_x, rep_y, n_close,
                   n > SIFT_ABOVE_MEMBERS)
        # The sums of an agent without a close pair are zero: divided by 1 rather than
        # skipped, the loop needs no branch (an unpredictable one in a crowd) and runs in SIMD.
        for j in range(n):
            rep_x[j] = rep_x[j] / max(n_close[j], 1.0)
        for j in range(n):
            rep_y[j] = rep_y[j] / max(n_close[j], 1.0)
        return
    mx, my, sum_x, sum_y = work[2], work[3], work[4], work[5]
    n_members = count[1]
    for m in range(n_members):
        mx[m] = x[members[m]]
        my[m] = y[members[m]]
        sum_x[m] = 0.0
        sum_y[m] = 0.0
        n_close[m] = 0.0
    _pair_sums(mx, my, radius, pairs, count[0], sum_x, sum_y, n_close,
               n_members > SIFT_ABOVE_MEMBERS)
    for m in range(n_members):
        if n_close[m] > 0.0:
            rep_x[members[m]] = sum_x[m] / n_close[m]
            rep_y[members[m]] = sum_y[m] / n_close[m]


# Pairs `_pair_sums` sifts at a time: its buffer of close pairs stays in L1.
PAIR_CHUNK = 1024
# Members beyond which `_pair_sums` sifts: their positions (16 bytes each) then outgrow a
# 512 KB L2 cache, and a branch on a position still being loaded costs more than a second
# pass (ns per agent, one loop against sifting: N = 65536 6.1 against 4.0, 131072 13.7
# against 7.3; but 32768 1.3 against 2.5 and a clustered swarm of 1024 14 against 25).
SIFT_ABOVE_MEMBERS = 1 << 15
# Indices from the list are made unsigned: numba then skips its negative-index wrap-around,
# which took a third of the time of the pair loops.
_ZERO = np.uintp(0)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _pair_sums(x, y, radius, pairs, n_pairs, sum_x, sum_y, n_close, sift):
    """The sums of I and the counts N^a of `repulsion` over the first ``n_pairs`` pairs, in
    list order either way, so that runs stay bit-reproducible.

    With ``sift``, per chunk of pairs: their squared distances (loads free of any chain), a
    branch-free pass that notes the pairs inside R_i (a third to two thirds of those listed: a
    branch the CPU cannot predict), then the terms of those alone; the sums are those of the
    single loop, bit for bit. (With the note in the distance loop, each store's address would
    wait on the comparison before it, and the loads behind it too.)"""
    r2max = radius * radius
    if not sift:
        for k in range(n_pairs):
            j = np.uintp(pairs[0, k])
            other = np.uintp(pairs[1, k])
            dx = x[other] - x[j]
            dy = y[other] - y[j]
            r2 = dx * dx + dy * dy
            if r2 < r2max:
                _add_pair(j, other, dx, dy, r2, radius, sum_x, sum_y, n_close)
        return
    close = np.empty(PAIR_CHUNK, np.uintp)
    r2s = np.empty(PAIR_CHUNK)
    for start in range(0, n_pairs, PAIR_CHUNK):
        n_chunk = min(PAIR_CHUNK, n_pairs - start)
        for c in range(n_chunk):
            k = start + c
            dx = x[np.uintp(pairs[1, k])] - x[np.uintp(pairs[0, k])]
            dy = y[np.uintp(pairs[1, k])] - y[np.uintp(pairs[0, k])]
            r2s[c] = dx * dx + dy * dy
        n_in = _ZERO
        for c in range(n_chunk):
            close[n_in] = start + c
            n_in += np.uintp(r2s[c] < r2max)
        for c in range(n_in):
            k = close[c]
            j = np.uintp(pairs[0, k])
            other = np.uintp(pairs[1, k])
            dx = x[other] - x[j]
            dy = y[other] - y[j]
            _add_pair(j, other, dx, dy, dx * dx + dy * dy, radius, sum_x, sum_y, n_close)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _add_pair(j, other, dx, dy, r2, radius, sum_x, sum_y, n_close):
    """One pair inside R_i, d = (dx, dy) from j to other, into the sums of `_pair_sums`."""
    n_close[j] += 1.0
    n_close[other] += 1.0
    r = math.sqrt(r2)
    if r > COINCIDENT_DISTANCE:
        core = CORE_FRACTION * radius
        # (1 - R_i / |d|) / |d|, capped in the core
        f = (r - radius) / r2 if r > core else (1.0 - radius / core) / r
        sum_x[j] += f * dx
        sum_y[j] += f * dy
        sum_x[other] -= f * dx
        sum_y[other] -= f * dy


# Rows of the repulsion's scratch (`repulsion`): the result (x, y) and five member rows.
REPULSION_ROWS = 7


# -- the whole drift ---------------------------------------------------------------------------

# Scratch of the drift (`drift`), one block of SENSE_BLOCK agents at a time: rows of one flat
# array at fixed offsets, so that LLVM sees every access of the SIMD loop in one array at
# constant distances (no runtime alias checks, which stop it vectorising). The block stays in L1.
SENSE_BLOCK = 128
(B_PHI, B_PHI_GX, B_PHI_GY, B_UX, B_UY, B_ABSC, B_GCX, B_GCY, B_WALL_COS, B_WALL_SIN, B_TURN,
 B_DRIFT_X, B_DRIFT_Y, B_FAR_EDGE, B_I0, B_J0, B_WX, B_WY, B_SIN, B_COS) = (
    row * SENSE_BLOCK for row in range(20))
BLOCK_SIZE = 20 * SENSE_BLOCK


@nb.njit(cache=True, error_model="numpy", fastmath=elementary.FMA)
def drift(state, pulse, repelled, block, out, p, dx, corner_masks, tracer, tracer_gx,
          tracer_gy, has_flow, u, v, absc_field, gcx_field, gcy_field, lo, hi):
    """d(state)/dt of rows X, Y, THETA of agents [lo, hi) into ``out`` (N_DRIFT_ROWS, N).

    ``pulse`` (N,) holds beta(varphi) of the state's bell phases (`bell_pulses`): the stepper
    evaluates it once per stage and reuses the corrector's value in the next predictor.
    ``repelled`` holds the repulsion at the state's positions in rows 0 and 1 (x, y: what
    `repulsion` leaves in its ``work``): computed over the whole swarm first, it lets the
    rest run on any range of the agents. ``block`` (BLOCK_SIZE,) is scratch. Fields: tracer
    and its gradient at cell centres (ny, nx); the flow at the stage's time (face velocities
    u (ny, nx+1), v (ny+1, nx), |C| and grad |C| at centres).

    Per block of agents, a SIMD loop finds the square of cell centres around each; a scalar
    loop gathers what each senses (field values at scattered cells: half the time it took
    with the squares found inside it); branch-free loops, one per term in use, turn that into
    the turning rate and speed, which LLVM compiles to SIMD (the headings' sin and cos, the
    responses' exponentials, the square roots and divisions); and one loop per row writes
    the drift."""
    ny, nx = tracer.shape
    inv_dx = 1.0 / dx
    use_tracer = p[P_EPS_PHI0] > 0.0
    use_current = has_flow and p[P_EPS_U0] > 0.0
    use_vorticity = has_flow and p[P_EPS_C0] > 0.0
    wall_turning = p[P_WALL_TURNING]  # kappa
    # Rows of the range, indexed from 0: numba then knows no index is negative (a loop from
    # ``lo`` would pay its negative-index wrap-around at every access, and lose SIMD).
    xs, ys, thetas, noises = state[X, lo:hi], state[Y, lo:hi], state[THETA, lo:hi], \
        state[NOISE, lo:hi]
    pulse = pulse[lo:hi]
    rep_x, rep_y = repelled[0, lo:hi], repelled[1, lo:hi]
    drift_x, drift_y, drift_theta = out[X, lo:hi], out[Y, lo:hi], out[THETA, lo:hi]
    if not has_flow:  # read below but not gathered
        block[B_UX:B_UX + SENSE_BLOCK] = 0.0
        block[B_UY:B_UY + SENSE_BLOCK] = 0.0
    far_edge_on = use_tracer and not tracer_edges_apart(p)
    if not far_edge_on:
        block[B_FAR_EDGE:B_FAR_EDGE + SENSE_BLOCK] = 1.0
    n = hi - lo
    for start in range(0, n, SENSE_BLOCK):
        m = min(SENSE_BLOCK, n - start)
        for b in range(m):  # the squares of cell centres around the agents (SIMD)
            i0, j0, wx, wy = corner_weights(xs[start + b], ys[start + b], inv_dx, nx, ny)
            block[B_I0 + b] = i0
            block[B_J0 + b] = j0
            block[B_WX + b] = wx
            block[B_WY + b] = wy
        for b in range(m):  # gather
            j = start + b
            x = xs[j]
            y = ys[j]
            i0 = cell_index(block[B_I0 + b])
            j0 = cell_index(block[B_J0 + b])
            wx = block[B_WX + b]
            wy = block[B_WY + b]
            mask = corner_masks[j0, i0]
            block[B_WALL_COS + b] = wall_turning * WALL_COS[mask]
            block[B_WALL_SIN + b] = wall_turning * WALL_SIN[mask]
            if has_flow:
                block[B_UX + b] = face_bilinear(u, x, y, inv_dx, 0.0, 0.5)
                block[B_UY + b] = face_bilinear(v, x, y, inv_dx, 0.5, 0.0)
            if use_vorticity or use_tracer:
                w00, w10, w01, w11 = fluid_weights(mask, wx, wy)
                if use_vorticity:
                    block[B_ABSC + b] = weighted(absc_field, i0, j0, w00, w10, w01, w11)
                    block[B_GCX + b] = weighted(gcx_field, i0, j0, w00, w10, w01, w11)
                    block[B_GCY + b] = weighted(gcy_field, i0, j0, w00, w10, w01, w11)
                if use_tracer:
                    block[B_PHI + b] = weighted(tracer, i0, j0, w00, w10, w01, w11)
                    block[B_PHI_GX + b] = weighted(tracer_gx, i0, j0, w00, w10, w01, w11)
                    block[B_PHI_GY + b] = weighted(tracer_gy, i0, j0, w00, w10, w01, w11)
        if far_edge_on:  # its own loop, so that the usual case pays nothing for it
            for b in range(m):
                block[B_FAR_EDGE + b] = _logistic(tracer_edges(block[B_PHI + b], p)[1])
        theta, noise, beta = thetas[start:], noises[start:], pulse[start:]
        for b in range(m):  # heading, wall turning and noise (SIMD)
            sin_t, cos_t = elementary.sincos(theta[b])
            # Turn to delta_n + pi, away from the wall, at kappa (0 away from walls).
            block[B_TURN + b] = (noise[b] + sin_t * block[B_WALL_COS + b]
                                 - cos_t * block[B_WALL_SIN + b])
            block[B_SIN + b] = sin_t
            block[B_COS + b] = cos_t
        if has_flow:
            for b in range(m):  # swimming plus the flow's velocity (SIMD)
                ux = block[B_UX + b]
                uy = block[B_UY + b]
                speed = swimming_speed(beta[b], math.sqrt(ux * ux + uy * uy), p)
                block[B_DRIFT_X + b] = ux + speed * block[B_COS + b]
                block[B_DRIFT_Y + b] = uy + speed * block[B_SIN + b]
        else:  # still water: the same sums with U = 0, without a square root and a division
            for b in range(m):
                speed = swimming_speed(beta[b], 0.0, p)
                block[B_DRIFT_X + b] = speed * block[B_COS + b]
                block[B_DRIFT_Y + b] = speed * block[B_SIN + b]
        # Each response in its own loop: a switch inside one loop would make LLVM evaluate
        # every response under masks, which it judges (on AVX2) slower than scalar code.
        if use_current:
            for b in range(m):  # + sign: stable heading is arg(U) + pi, against the current
                ux = block[B_UX + b]
                uy = block[B_UY + b]
                block[B_TURN + b] += (
                    p[P_EPS_U0] * response(p[P_S_U1], p[P_S_U2], math.sqrt(ux * ux + uy * uy))
                    * turn_toward(block[B_SIN + b], block[B_COS + b], ux, uy))
        if use_vorticity:
            for b in range(m):  # + sign: away from rising vorticity
                block[B_TURN + b] += (
                    p[P_EPS_C0] * response(p[P_S_C1], p[P_S_C2], block[B_ABSC + b])
                    * turn_toward(block[B_SIN + b], block[B_COS + b], block[B_GCX + b],
                                  block[B_GCY + b]))
        if use_tracer:
            for b in range(m):  # - sign: up the tracer gradient
                block[B_TURN + b] -= (
                    tracer_response(block[B_PHI + b], block[B_FAR_EDGE + b], p)
                    * turn_toward(block[B_SIN + b], block[B_COS + b], block[B_PHI_GX + b],
                                  block[B_PHI_GY + b]))
        # One output row per loop: few enough arrays for LLVM to vectorise with alias checks.
        out_x, out_y, out_theta = drift_x[start:], drift_y[start:], drift_theta[start:]
        for b in range(m):
            out_x[b] = block[B_DRIFT_X + b] + rep_x[start + b]
        for b in range(m):
            out_y[b] = block[B_DRIFT_Y + b] + rep_y[start + b]
        for b in range(m):
            out_theta[b] = block[B_TURN + b]


def initial_state(cfg: Config, grid, rng: np.random.Generator) -> np.ndarray:
    """N agents uniform in the centred square ``init_box`` (redrawn if they fall in a solid
    cell), theta and varphi uniform, L from its stationary law N(0, D_theta / lambda)."""
    n, box = cfg.agents.n, cfg.agents.init_box
    state = np.zeros((N_VARS, n))
    lo = 0.5 * (grid.size - box)
    pos = lo + box * rng.random((2, n))
    for _ in range(100):
        bad = grid.in_solid(pos[0], pos[1])
        if not bad.any():
            break
        pos[:, bad] = lo + box * rng.random((2, int(bad.sum())))
    else:
        raise ValueError("agents.init_box lies (almost) entirely in solid cells")
    state[X], state[Y] = pos
    state[THETA] = rng.uniform(-np.pi, np.pi, n)
    state[NOISE] = rng.normal(0.0, np.sqrt(cfg.noise.d_theta / cfg.noise.lambda_theta), n)
    state[BELL] = rng.uniform(0.0, 2 * np.pi, n)
    return state
