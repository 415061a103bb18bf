"""One compiled loop that advances agents and tracer by many steps of dt.

Per step (MODEL.md "Integration"): draw the step's g dW; refresh the Verlet list if needed
(now and then sorting the agents' storage in spatial order first);
drift at the current state; the Heun predictor (integrator.py, row by row), its wall reset
and the list check; drift at the predicted state (with the flow at t + dt); the Heun
corrector, its wall reset and the list check for the next step, then onto the state with
wrapped angles, and the bell closures' deposits; the tracer is transported over dt and its
gradient refreshed.
Only this module knows the order of the stages; the physics is in model.py and tracer.py, the
scheme in integrator.py and the walls in grid.py.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .grid import blend, gradient, in_open_interior, reset_into_fluid
from .integrator import correct, draw_increments, predict
from .model import BELL, NOISE, P_JV, P_RI, THETA, X, Y, bell_pulses, drift
from .neighbors import (
    CELL_SIZE,
    CELLS_X,
    HALF_SKIN,
    RADIUS,
    SERVED,
    build_cell_list,
    build_neighbor_list,
    field_cell_order,
    outside_skin,
    put_slots,
    retune,
    sort_slots,
    take_slots,
)
from .tracer import apply_source, deposit, transport

TWO_PI = 2.0 * math.pi
# The slots are sorted at every SORT_EVERY-th list build (if it starts a step): agents cross
# a cell of the cell list in hundreds of steps, a list lasts 10-80.
SORT_EVERY = 8


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def advance(n_steps, dt, t0, step0, key, noise_rows, noise_amplitude, increments, agents,
            state, slot_agent, agent_slot, p, affine, dx, size, solid, interior, corner_masks,
            stencil, tracer, tracer_gx, tracer_gy, r_s, c_phi, d_phi, gamma,
            has_flow, t_a, t_b, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
            search, table_size, bucket_start, cursor, order, sort_count,
            sorted_x, sorted_y, bucket_of, nbr_pairs, nbr_count, nbr_members, member_of,
            ref_x, ref_y, predicted, drift0, drift1, pulse, pulse_next, work, block, source,
            kernel_x, kernel_y, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix, flux_x, flux_y,
            counters):
    """Advance ``agents`` (5, N) and ``tracer`` (ny, nx) in place by ``n_steps`` steps from t0.

    The agents are stepped in ``state`` (5, N), their storage: slot s holds agent
    ``slot_agent[s]`` (``agent_slot`` is scratch for the inverse). Now and then, at a list
    build that starts a step, the slots are put in spatial order (HOOMD's spatial sorting:
    by field-grid cell, then cell-list cell, `field_cell_order`), so that the neighbour
    search, the repulsion and the field lookups walk memory in order (N = 131072 on grid 2:
    12 % faster than unsorted; at grid 2's density in a tank scaled to N = 131072, the field
    cells first: 94-114 -> 81-84 ns per agent-step). The order persists from call to call
    (the caller keeps ``slot_agent``), so results do not depend on how a run is cut into
    calls, and each agent draws the same noise wherever it is stored.

    Each step draws its Wiener increments g dW of the ``noise_rows`` (k,) into the first k
    rows of ``increments`` (2k, N), with g sqrt(dt) = ``noise_amplitude`` (k,), counter-based
    under the noise ``key`` (2,) by the step's number (``step0`` is that of the first step;
    `draw_increments`, which at even steps leaves the next step's in the last k rows).

    ``p`` holds the packed parameters and ``affine`` the drift of the affine rows
    (`model.affine`); ``interior`` is the grid's `open_interior` (the walls' fast test). The
    flow is linear in time between snapshots a (t_a) and b (t_b); outside [t_a, t_b] it is
    held at the nearer one. ``counters`` (3,) int64 accumulates [bell closures, wall resets,
    neighbour-list builds]. All other arrays are preallocated scratch.

    Returns (steps done, pairs needed): when the Verlet list outgrows ``nbr_pairs`` the
    loop stops before the step and reports the size needed; the caller grows the buffer and
    calls again (nothing of the unfinished step has been applied)."""
    n = state.shape[1]
    take_slots(agents, slot_agent, state, agent_slot)
    decay = math.exp(-gamma * dt)
    span = t_b - t_a
    skin2 = search[HALF_SKIN] * search[HALF_SKIN]
    bell_pulses(state[BELL], p[P_JV], pulse)
    stale = False
    for j in range(n):
        stale = stale or outside_skin(state[X, j], state[Y, j], ref_x[j], ref_y[j], skin2)
    k = noise_rows.shape[0]
    current, ahead = increments[:k], increments[k:]
    drawn_ahead = False  # ``ahead`` holds this step's increments
    for step in range(n_steps):
        t = t0 + step * dt
        w0 = 0.0
        w1 = 0.0
        if has_flow and span > 0.0:
            w0 = min(max((t - t_a) / span, 0.0), 1.0)
            w1 = min(max((t + dt - t_a) / span, 0.0), 1.0)
        if drawn_ahead:
            current[:, :] = ahead
        else:
            draw_increments(key, step0 + step, noise_amplitude, current, slot_agent, ahead)
        drawn_ahead = (step0 + step) % 2 == 0

        if stale:
            if counters[2] % SORT_EVERY == 0:
                build_cell_list(state[X], state[Y], search[CELL_SIZE], int(search[CELLS_X]),
                                table_size, bucket_start, cursor, order, sorted_x, sorted_y,
                                bucket_of)
                field_cell_order(state[X], state[Y], dx, solid.shape[1], solid.shape[0],
                                 sort_count, order, bucket_of)
                # ``predicted`` and ``member_of`` are free here: scratch for the sort.
                sort_slots(bucket_of, state, pulse, increments, slot_agent, agent_slot,
                           predicted, member_of)
            needed = _rebuild(state[X], state[Y], search, p[P_RI], size, table_size,
                              bucket_start, cursor, order, sorted_x, sorted_y, bucket_of,
                              nbr_pairs, nbr_count, nbr_members, member_of, ref_x, ref_y,
                              counters)
            if needed > nbr_pairs.shape[1]:
                put_slots(state, slot_agent, agents)
                return step, needed
            skin2 = search[HALF_SKIN] * search[HALF_SKIN]
        if has_flow:  # the flow at t, blended once per stage rather than per agent
            _blend_flow(w0, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
                        u_mix, v_mix, absc_mix, gcx_mix, gcy_mix)
        drift(state, pulse, work, block, drift0, p, dx, corner_masks, tracer, tracer_gx,
              tracer_gy, has_flow, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix, nbr_pairs,
              nbr_count, nbr_members)
        predict(state, drift0, affine, dt, noise_rows, current, predicted)
        stale = _reset_moves(state, predicted, dx, size, solid, interior, ref_x, ref_y,
                             skin2, counters, False)
        if stale:
            needed = _rebuild(predicted[X], predicted[Y], search, p[P_RI], size, table_size,
                              bucket_start, cursor, order, sorted_x, sorted_y, bucket_of,
                              nbr_pairs, nbr_count, nbr_members, member_of, ref_x, ref_y,
                              counters)
            if needed > nbr_pairs.shape[1]:
                put_slots(state, slot_agent, agents)
                return step, needed
            skin2 = search[HALF_SKIN] * search[HALF_SKIN]
        bell_pulses(predicted[BELL], p[P_JV], pulse_next)
        if has_flow:  # ... and at t + dt
            _blend_flow(w1, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
                        u_mix, v_mix, absc_mix, gcx_mix, gcy_mix)
        drift(predicted, pulse_next, work, block, drift1, p, dx, corner_masks, tracer,
              tracer_gx, tracer_gy, has_flow, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix,
              nbr_pairs, nbr_count, nbr_members)
        # The corrector into ``predicted`` (no longer needed), then onto the state with the
        # wall reset (which needs the old position), wrapped angles and the bell closures.
        correct(state, drift0, drift1, predicted, affine, dt, noise_rows, current, predicted)
        stale = _reset_moves(state, predicted, dx, size, solid, interior, ref_x, ref_y,
                             skin2, counters, True)
        closures = _take_corrected(predicted, state)
        if closures > 0 and c_phi > 0.0:  # in slot order, as the closures' count is
            bell_new = predicted[BELL]
            for j in range(n):
                if bell_new[j] >= TWO_PI:
                    deposit(state[X, j], state[Y, j], dx, r_s, c_phi, solid, source,
                            kernel_x, kernel_y)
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
        search[SERVED] += 1.0
    put_slots(state, slot_agent, agents)
    return n_steps, 0


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _reset_moves(state, moved, dx, size, solid, interior, ref_x, ref_y, skin2, counters,
                 count):
    """The wall reset (`reset_into_fluid`) of the moves from ``state`` to ``moved``, applied to
    ``moved``; resets are counted in ``counters[1]`` if ``count``. Returns whether a position
    left its Verlet skin (`outside_skin`).

    A SIMD loop settles the moves that end inside the grid's open interior (all of them, away
    from the walls) with two comparisons per axis; a second loop, only if some did not,
    gives those the full test."""
    xs, ys = moved[X], moved[Y]
    stale = False
    near = 0
    for j in range(xs.shape[0]):
        x, y = xs[j], ys[j]
        inside = in_open_interior(x, y, interior)
        near += not inside
        stale |= inside & outside_skin(x, y, ref_x[j], ref_y[j], skin2)
    if near == 0:
        return stale
    for j in range(xs.shape[0]):
        x, y = xs[j], ys[j]
        if not in_open_interior(x, y, interior):
            x, y, was_reset = reset_into_fluid(state[X, j], state[Y, j], x, y, dx, size,
                                               solid)
            xs[j] = x
            ys[j] = y
            if count:
                counters[1] += was_reset
            stale |= outside_skin(x, y, ref_x[j], ref_y[j], skin2)
    return stale


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _take_corrected(corrected, state):
    """The corrected agents onto ``state``, headings wrapped into [-pi, pi] and bell phases
    into [0, 2 pi); returns the bell closures, the crossings of varphi = 0 mod 2 pi (the
    phases still >= 2 pi in ``corrected``). Branch-free row loops (SIMD)."""
    for v in (X, Y, NOISE):
        state[v, :] = corrected[v]
    theta_in, theta_out = corrected[THETA], state[THETA]
    for j in range(theta_in.shape[0]):
        theta = theta_in[j]
        wrapped = theta - TWO_PI * np.floor((theta + math.pi) / TWO_PI)
        theta_out[j] = wrapped if (theta > math.pi) | (theta < -math.pi) else theta
    bell_in, bell_out = corrected[BELL], state[BELL]
    closures = 0
    for j in range(bell_in.shape[0]):
        bell = bell_in[j]
        closed = bell >= TWO_PI
        bell_out[j] = bell - TWO_PI * np.floor(bell / TWO_PI) if closed else bell
        closures += closed
    return closures


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _rebuild(x, y, search, interaction_radius, size, table_size, bucket_start, cursor, order,
             sorted_x, sorted_y, bucket_of, pairs, count, members, member_of, ref_x, ref_y,
             counters):
    """A new Verlet list for positions (x, y), its skin chosen first (`retune`), counted in
    ``counters[2]``. Returns the pairs it needs: more than the capacity, nothing valid was
    written."""
    retune(search, count[0], x.shape[0], interaction_radius, size)
    counters[2] += 1
    return build_neighbor_list(x, y, search[RADIUS], search[CELL_SIZE], int(search[CELLS_X]),
                               table_size, bucket_start, cursor, order, sorted_x, sorted_y,
                               bucket_of, pairs, count, members, member_of, ref_x, ref_y)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _blend_flow(w, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
                u, v, absc, gcx, gcy):
    blend(u_a, u_b, w, u)
    blend(v_a, v_b, w, v)
    blend(absc_a, absc_b, w, absc)
    blend(gcx_a, gcx_b, w, gcx)
    blend(gcy_a, gcy_b, w, gcy)
