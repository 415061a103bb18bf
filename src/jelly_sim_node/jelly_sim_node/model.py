"""The ABP-jellyfish equations (MODEL.md "Agents"): the drift of every agent variable.

Agent state is one array ``state`` of shape (5, N), rows:
    X = 0: x [m], Y = 1: y [m], THETA = 2: heading theta [rad],
    NOISE = 3: angular noise L [rad/s], BELL = 4: bell phase varphi [rad].
`drift` evaluates d(state)/dt; the noise enters only L, additively, with amplitude
sqrt(2 D_theta) (`diffusion`). The integrator (integrator.py) knows none of this.

Each term is a small kernel: swimming speed, repulsion, flow responses, tracer response and
wall turning; `drift` sums them. Parameters arrive packed in a float64 vector (`pack`).

Kernels compile with numba's numpy error model: every division that can meet a zero is
guarded in the code, and the per-division Python checks would cost a third of the drift.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .grid import corner_weights, face_bilinear, fluid_weights, weighted
from .params import Config

X, Y, THETA, NOISE, BELL = 0, 1, 2, 3, 4
N_VARS = 5

# Indices into the packed parameter vector.
(P_V0, P_V1, P_V2, P_JV, P_OMEGA, P_RI, P_LAMBDA, P_EPS_U0, P_S_U1, P_S_U2, P_EPS_C0,
 P_S_C1, P_S_C2, P_EPS_PHI0, P_S_PHI1, P_S_PHI2) = range(16)
N_PARAMS = 16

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
    return p


def diffusion(cfg: Config) -> np.ndarray:
    """Additive noise amplitude per state row: only L is driven, by sqrt(2 D_theta) dW."""
    g = np.zeros(N_VARS)
    g[NOISE] = math.sqrt(2.0 * cfg.noise.d_theta)
    return g


# -- terms -------------------------------------------------------------------------------------

@nb.njit(cache=True, error_model="numpy", inline="always")
def response(p1, p2, s):
    """T(p1, p2, s) = (1 + tanh(p1 (s - p2))) / 2: a smooth on-off switch at s = p2.

    Evaluated as the equal logistic 1 / (1 + exp(-2 p1 (s - p2))): half the cost of tanh and
    accurate where T is tiny (1 + tanh loses all digits there). Far from the threshold it
    skips the exp: below 4e-18 it returns 0 (such a torque changes no bit of a heading of
    order 1 in a step) and above 1 - 4e-18 it returns 1 (what the division rounds to)."""
    a = p1 * (s - p2)
    if a < -20.0:
        return 0.0
    if a > 20.0:
        return 1.0
    return 1.0 / (1.0 + math.exp(-2.0 * a))


@nb.njit(cache=True, error_model="numpy", inline="always")
def bell_pulse(bell_phase, jv):
    """beta(varphi) = exp(J_v (cos varphi - 1)): 1 with the bell closed, small when open."""
    return math.exp(jv * (math.cos(bell_phase) - 1.0))


@nb.njit(cache=True, error_model="numpy")
def bell_pulses(bell_phase, jv, out):
    """`bell_pulse` of every agent into ``out``."""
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
    if norm == 0.0:
        return 0.0
    return (sin_theta * gx - cos_theta * gy) / norm


@nb.njit(cache=True, error_model="numpy", inline="always")
def tracer_response(phi, p):
    """eps_phi = eps_phi0 T(S1, S2, phi) T(S1, S2 - 1, -phi): on for S2 < phi < 1 - S2."""
    s1, s2 = p[P_S_PHI1], p[P_S_PHI2]
    lower = response(s1, s2, phi)
    if lower == 0.0:
        return 0.0
    return p[P_EPS_PHI0] * lower * response(s1, s2 - 1.0, -phi)


@nb.njit(cache=True, error_model="numpy", inline="always")
def wall_normal(solid, i0, j0):
    """(B, delta_n) of Appendix A from the square of cell centres around the agent.

    B0 = north-east, B1 = south-east, B2 = south-west, B3 = north-west corner (MODEL.md);
    B = 1 if any corner is solid (MODEL.md's decision; the paper's polynomial differs only
    when all four are solid), delta_n points toward the solid corners."""
    b0 = 1.0 if solid[j0 + 1, i0 + 1] else 0.0
    b1 = 1.0 if solid[j0, i0 + 1] else 0.0
    b2 = 1.0 if solid[j0, i0] else 0.0
    b3 = 1.0 if solid[j0 + 1, i0] else 0.0
    if b0 + b1 + b2 + b3 == 0.0:
        return 0.0, 0.0
    delta_n = math.pi * (b0 / 4.0 - b1 / 4.0 + b2 * 5.0 / 4.0 - b3 * 5.0 / 4.0
                         + b0 * b3 * 1.5 - b1 * b2 * 1.5 - b2 * b3)
    return 1.0, delta_n


@nb.njit(cache=True, error_model="numpy", inline="always")
def repulsion(j, x, y, radius, nbr_start, nbr_index):
    """(1/N^a) sum_k I(x_k, x_j), I = d_hat (1 - R_i/|d|), d = x_k - x_j, over |d| < R_i.

    Candidates come from the Verlet list of agent j (neighbors.py)."""
    xj = x[j]
    yj = y[j]
    r2max = radius * radius
    core = CORE_FRACTION * radius
    sum_x = 0.0
    sum_y = 0.0
    count = 0
    for k in range(nbr_start[j], nbr_start[j + 1]):
        other = nbr_index[k]
        dx = x[other] - xj
        dy = y[other] - yj
        r2 = dx * dx + dy * dy
        if r2 < r2max:
            count += 1
            r = math.sqrt(r2)
            if r > COINCIDENT_DISTANCE:
                f = (1.0 - radius / max(r, core)) / r
                sum_x += f * dx
                sum_y += f * dy
    if count == 0:
        return 0.0, 0.0
    return sum_x / count, sum_y / count


# -- the whole drift ---------------------------------------------------------------------------

@nb.njit(cache=True, error_model="numpy")
def drift(state, pulse, out, p, dx, size, solid,
          tracer, tracer_gx, tracer_gy,
          has_flow, u, v, absc_field, gcx_field, gcy_field, nbr_start, nbr_index):
    """d(state)/dt for all agents into ``out`` (5, N).

    ``pulse`` (N,) holds beta(varphi) of the state's bell phases (`bell_pulses`): the stepper
    evaluates it once per stage and reuses the corrector's value in the next predictor.
    Fields: tracer and its gradient at cell centres (ny, nx); the flow at the stage's time
    (face velocities u (ny, nx+1), v (ny+1, nx), |C| and grad |C| at centres). The Verlet list
    must be valid for ``state``'s positions."""
    ny, nx = solid.shape
    n = state.shape[1]
    lam = p[P_LAMBDA]
    use_tracer = p[P_EPS_PHI0] > 0.0
    use_current = p[P_EPS_U0] > 0.0
    use_vorticity = p[P_EPS_C0] > 0.0
    for j in range(n):
        x = state[X, j]
        y = state[Y, j]
        theta = state[THETA, j]
        sin_t = math.sin(theta)
        cos_t = math.cos(theta)
        i0, j0, wx, wy = corner_weights(x, y, dx, nx, ny)

        ux = 0.0
        uy = 0.0
        turn = state[NOISE, j]
        if has_flow:
            ux = face_bilinear(u, x, y, dx, 0.0, 0.5)
            uy = face_bilinear(v, x, y, dx, 0.5, 0.0)
        speed_u = math.sqrt(ux * ux + uy * uy)
        if use_current and speed_u > 0.0:
            # + sign: stable heading is arg(U) + pi, against the current.
            turn += (p[P_EPS_U0] * response(p[P_S_U1], p[P_S_U2], speed_u)
                     * (sin_t * ux - cos_t * uy) / speed_u)
        if (has_flow and use_vorticity) or use_tracer:
            w00, w10, w01, w11 = fluid_weights(solid, i0, j0, wx, wy)
        if has_flow and use_vorticity:
            absc = weighted(absc_field, i0, j0, w00, w10, w01, w11)
            gcx = weighted(gcx_field, i0, j0, w00, w10, w01, w11)
            gcy = weighted(gcy_field, i0, j0, w00, w10, w01, w11)
            # + sign: away from rising vorticity.
            turn += (p[P_EPS_C0] * response(p[P_S_C1], p[P_S_C2], absc)
                     * turn_toward(sin_t, cos_t, gcx, gcy))
        if use_tracer:
            eps_phi = tracer_response(weighted(tracer, i0, j0, w00, w10, w01, w11), p)
            if eps_phi > 0.0:
                gx = weighted(tracer_gx, i0, j0, w00, w10, w01, w11)
                gy = weighted(tracer_gy, i0, j0, w00, w10, w01, w11)
                # - sign: up the tracer gradient.
                turn -= eps_phi * turn_toward(sin_t, cos_t, gx, gy)
        near_wall, delta_n = wall_normal(solid, i0, j0)
        if near_wall > 0.0:
            # Turn to delta_n + pi, away from the wall, at pi rad/s.
            turn += math.pi * math.sin(theta - delta_n)

        speed = swimming_speed(pulse[j], speed_u, p)
        rep_x, rep_y = repulsion(j, state[X], state[Y], p[P_RI], nbr_start, nbr_index)
        out[X, j] = ux + speed * cos_t + rep_x
        out[Y, j] = uy + speed * sin_t + rep_y
        out[THETA, j] = turn
        out[NOISE, j] = -lam * state[NOISE, j]
        out[BELL, j] = p[P_OMEGA]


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
