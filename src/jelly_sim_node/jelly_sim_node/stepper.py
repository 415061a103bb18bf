"""One compiled loop that advances agents and tracer by many steps of dt.

Per step (MODEL.md "Integration"): take the step's dW; refresh the Verlet list if needed;
drift at the current state; one pass writes the Heun predictor, its wall reset and the list
check; drift at the predicted state (with the flow at t + dt); one pass writes the Heun
corrector, its wall reset, the wrapped angles, the bell closures' deposits and the list check
for the next step; the tracer is transported over dt and its gradient refreshed.
Only this module knows the order of the stages; the physics is in model.py and tracer.py, the
scheme in integrator.py and the walls in grid.py.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .grid import blend, gradient, reset_into_fluid
from .integrator import heun_correct, heun_predict
from .model import BELL, N_VARS, P_JV, THETA, X, Y, bell_pulses, drift
from .neighbors import build_neighbor_list, outside_skin
from .tracer import apply_source, deposit, transport

TWO_PI = 2.0 * math.pi


@nb.njit(cache=True, error_model="numpy")
def advance(n_steps, dt, t0, noise_rows, increments, state, p, dx, size, solid, corner_masks,
            stencil, tracer, tracer_gx, tracer_gy, r_s, c_phi, d_phi, gamma,
            has_flow, t_a, t_b, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
            nbr_radius, half_skin, cell_size, cells_x, table_size, bucket_start, cursor, order,
            sorted_x, sorted_y, bucket_of, nbr_start, nbr_index, ref_x, ref_y,
            predicted, drift0, drift1, pulse, pulse_next, work, source, kernel_x, kernel_y,
            u_mix, v_mix, absc_mix, gcx_mix, gcy_mix, flux_x, flux_y, counters):
    """Advance ``state`` (5, N) and ``tracer`` (ny, nx) in place by ``n_steps`` steps from t0.

    ``increments`` (n_steps, k, N) are the Wiener increments g dW of the ``noise_rows`` (k,).

    The flow is linear in time between snapshots a (t_a) and b (t_b); outside [t_a, t_b] it is
    held at the nearer one. ``counters`` (3,) int64 accumulates [bell closures, wall resets,
    neighbour-list builds]. All other arrays are preallocated scratch.

    Returns (steps done, entries needed): when the Verlet list outgrows ``nbr_index`` the
    loop stops before the step and reports the size needed; the caller grows the buffer and
    calls again (nothing of the unfinished step has been applied)."""
    n = state.shape[1]
    decay = math.exp(-gamma * dt)
    span = t_b - t_a
    skin2 = half_skin * half_skin
    # noise_slot[v]: the row of ``increments`` driving state row v, or -1.
    noise_slot = np.full(N_VARS, -1, np.int64)
    for r in range(noise_rows.shape[0]):
        noise_slot[noise_rows[r]] = r
    bell_pulses(state[BELL], p[P_JV], pulse)
    stale = False
    for j in range(n):
        stale = stale or outside_skin(state[X, j], state[Y, j], ref_x[j], ref_y[j], skin2)
    for step in range(n_steps):
        t = t0 + step * dt
        w0 = 0.0
        w1 = 0.0
        if has_flow and span > 0.0:
            w0 = min(max((t - t_a) / span, 0.0), 1.0)
            w1 = min(max((t + dt - t_a) / span, 0.0), 1.0)
        dw = increments[step]

        if stale:
            needed = build_neighbor_list(state[X], state[Y], nbr_radius, cell_size, cells_x,
                                         table_size, bucket_start, cursor, order, sorted_x,
                                         sorted_y, bucket_of, nbr_start, nbr_index, ref_x, ref_y)
            counters[2] += 1
            if needed > nbr_index.shape[0]:
                return step, needed
        if has_flow:  # the flow at t, blended once per stage rather than per agent
            _blend_flow(w0, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
                        u_mix, v_mix, absc_mix, gcx_mix, gcy_mix)
        drift(state, pulse, work, drift0, p, dx, corner_masks, tracer, tracer_gx,
              tracer_gy, has_flow, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix, nbr_start,
              nbr_index)
        stale = False
        for j in range(n):  # predictor
            for v in range(N_VARS):
                slot = noise_slot[v]
                predicted[v, j] = heun_predict(state[v, j], drift0[v, j], dt,
                                               dw[slot, j] if slot >= 0 else 0.0)
            xp, yp, _ = reset_into_fluid(state[X, j], state[Y, j], predicted[X, j],
                                         predicted[Y, j], dx, size, solid)
            predicted[X, j] = xp
            predicted[Y, j] = yp
            stale = stale or outside_skin(xp, yp, ref_x[j], ref_y[j], skin2)

        if stale:
            needed = build_neighbor_list(predicted[X], predicted[Y], nbr_radius, cell_size,
                                         cells_x, table_size, bucket_start, cursor, order,
                                         sorted_x, sorted_y, bucket_of, nbr_start, nbr_index,
                                         ref_x, ref_y)
            counters[2] += 1
            if needed > nbr_index.shape[0]:
                return step, needed
        bell_pulses(predicted[BELL], p[P_JV], pulse_next)
        if has_flow:  # ... and at t + dt
            _blend_flow(w1, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
                        u_mix, v_mix, absc_mix, gcx_mix, gcy_mix)
        drift(predicted, pulse_next, work, drift1, p, dx, corner_masks, tracer,
              tracer_gx, tracer_gy, has_flow, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix,
              nbr_start, nbr_index)
        stale = False
        closures = 0
        for j in range(n):  # corrector
            x_old = state[X, j]
            y_old = state[Y, j]
            for v in range(N_VARS):
                slot = noise_slot[v]
                state[v, j] = heun_correct(state[v, j], drift0[v, j], drift1[v, j], dt,
                                           dw[slot, j] if slot >= 0 else 0.0)
            x_new, y_new, was_reset = reset_into_fluid(x_old, y_old, state[X, j], state[Y, j],
                                                       dx, size, solid)
            state[X, j] = x_new
            state[Y, j] = y_new
            counters[1] += was_reset
            stale = stale or outside_skin(x_new, y_new, ref_x[j], ref_y[j], skin2)
            # A bell closure is each crossing of varphi = 0 mod 2 pi.
            if state[BELL, j] >= TWO_PI:
                state[BELL, j] -= TWO_PI * math.floor(state[BELL, j] / TWO_PI)
                if c_phi > 0.0:
                    deposit(x_new, y_new, dx, r_s, c_phi, solid, source, kernel_x, kernel_y)
                closures += 1
            theta = state[THETA, j]
            if theta > math.pi or theta < -math.pi:
                state[THETA, j] = theta - TWO_PI * math.floor((theta + math.pi) / TWO_PI)
        # The corrector's bell phase is the predictor's (varphi + Omega dt), up to the last bit
        # and 2 pi: its pulse serves the next predictor.
        pulse, pulse_next = pulse_next, pulse
        counters[0] += closures
        if closures > 0:
            apply_source(tracer, source, c_phi)

        if has_flow:  # the tracer moves with the flow at mid-step
            wm = 0.5 * (w0 + w1)
            blend(u_a, u_b, wm, u_mix)
            blend(v_a, v_b, wm, v_mix)
        transport(tracer, solid, u_mix, v_mix, has_flow, d_phi, decay, dx, dt, flux_x, flux_y)
        gradient(tracer, stencil, tracer_gx, tracer_gy)
    return n_steps, 0


@nb.njit(cache=True, error_model="numpy")
def _blend_flow(w, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
                u, v, absc, gcx, gcy):
    blend(u_a, u_b, w, u)
    blend(v_a, v_b, w, v)
    blend(absc_a, absc_b, w, absc)
    blend(gcx_a, gcx_b, w, gcx)
    blend(gcy_a, gcy_b, w, gcy)
