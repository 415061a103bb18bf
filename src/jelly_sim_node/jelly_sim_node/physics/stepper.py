"""One compiled loop that advances agents and tracer by many steps of dt.

Per step (MODEL.md "Integration"): refresh the Verlet list if needed (now and then sorting
the agents' storage in spatial order first); the repulsion at the current state, then chunk
by chunk of agents the step's g dW, the drift, the Heun predictor (integrator.py), its wall
reset and the list check; the repulsion at the predicted state, then chunk by chunk the drift
there (with the flow at t + dt), the Heun corrector, its wall reset and the list check for the
next step, onto the state with wrapped angles; the bell closures' deposits; the tracer is
transported over dt and its gradient refreshed. The chunks keep a stage's rows in L2 and are
what threads share out (`advance_threaded`), with the same bits as one core.
Only this module knows the order of the stages; the physics is in model.py and tracer.py, the
scheme in integrator.py and the walls in grid.py.

The step's state is a few named tuples of arrays (JAX-MD style), built here: `Coefficients`
(`coefficients`), `Tank` (`tank`), `Swarm`, `TracerFields`, the Verlet list (`NeighborList`)
and `Scratch` (`allocate`), and the flow between two snapshots (`FlowPair`, `flow_pair`).
"""

from __future__ import annotations

import math
import types
from typing import NamedTuple

import numba as nb
import numpy as np

from jelly_sim_node.params import Config
from jelly_sim_node.physics import model, philox
from jelly_sim_node.physics.grid import (
    Grid,
    blend,
    gradient,
    in_open_interior,
    reset_into_fluid,
)
from jelly_sim_node.physics.integrator import correct, draw_increments, noise_rows, predict
from jelly_sim_node.physics.model import (
    BELL,
    BLOCK_SIZE,
    NOISE,
    P_JV,
    P_RI,
    THETA,
    X,
    Y,
    bell_pulses,
    drift,
    repulsion,
)
from jelly_sim_node.physics.neighbors import (
    CELL_SIZE,
    CELLS_X,
    HALF_SKIN,
    RADIUS,
    SERVED,
    SKIN_FRACTIONS,
    NeighborList,
    build_cell_list,
    build_neighbor_list,
    field_cell_order,
    outside_skin,
    put_slots,
    retune,
    sort_slots,
    take_slots,
)
from jelly_sim_node.physics.tracer import (
    apply_source,
    deposit,
    transport,
    transport_fluxes,
    transport_update,
)

TWO_PI = 2.0 * math.pi
# The slots are sorted at every SORT_EVERY-th list build (if it starts a step): agents cross
# a cell of the cell list in hundreds of steps, a list lasts 10-80.
SORT_EVERY = 8


# Agents per chunk of a Heun stage: the rows a stage reads and writes (~170 bytes per agent,
# 350 KB) stay in a 512 KB L2 cache from kernel to kernel, and the chunks are what threads
# share out.
CHUNK = 2048


# Cells per chunk of rows of the tracer's transport and gradient: grids of fewer (grid 2 has
# 1681 cells) are stepped in one go, and larger ones shared out to threads by rows.
ROW_CHUNK_CELLS = 8192


def chunk_count(n_agents: int) -> int:
    """The chunks `advance` cuts N agents into (its ``chunk_counts`` has a column each)."""
    return max(1, -(-n_agents // CHUNK))


class Coefficients(NamedTuple):
    """What the step takes from the config and the seed (`coefficients`)."""

    params: np.ndarray  # (model.N_PARAMS,) `model.pack`
    affine: np.ndarray  # (2, 5) the affine rows' drift, `model.affine`
    wall_torque: np.ndarray  # (2, 16) the wall torque's tables, `model.wall_torque`
    noise_rows: np.ndarray  # (k,) int64: the state rows with noise
    noise_amplitude: np.ndarray  # (k,) their g sqrt(dt)
    noise_key: np.ndarray  # (2,) uint64: the Philox key of the seed
    source_radius: float  # R_s [m]
    deposit_reach: float  # the deposit's cut, tracer.deposit_cutoff R_s [m]
    tracer_per_closure: float  # C_phi: the tracer a bell closure deposits
    tracer_diffusivity: float  # D_phi [m^2/s]
    tracer_decay_rate: float  # Gamma [1/s]


class Tank(NamedTuple):
    """The grid's arrays the step reads (`tank`)."""

    dx: float  # cell edge [m]
    size: float  # tank edge [m]
    solid: np.ndarray  # (ny, nx) bool
    interior: np.ndarray  # `Grid.interior`: the walls' fast test
    corner_masks: np.ndarray  # `Grid.corner_masks`
    stencil: np.ndarray  # `Grid.stencil`: the tracer gradient's


class Swarm(NamedTuple):
    """The agents, in agent order and as stored while stepped; kept from call to call."""

    agents: np.ndarray  # (5, N) in agent order: the state callers read
    slots: np.ndarray  # (5, N) the same agents in storage order
    slot_agent: np.ndarray  # (N,) int64: slot s holds agent slot_agent[s]
    agent_slot: np.ndarray  # (N,) int64 scratch: the inverse


class TracerFields(NamedTuple):
    """phi and its gradient at the cell centres, (ny, nx) each."""

    tracer: np.ndarray
    gradient_x: np.ndarray
    gradient_y: np.ndarray


class FlowPair(NamedTuple):
    """The flow between snapshots a and b (`flow_pair`): MAC velocities, |omega| and its
    gradient at times ``time_a`` <= ``time_b``; ``moving`` is False for still water."""

    moving: bool
    time_a: float
    time_b: float
    u_a: np.ndarray  # (ny, nx + 1)
    v_a: np.ndarray  # (ny + 1, nx)
    u_b: np.ndarray
    v_b: np.ndarray
    abs_vorticity_a: np.ndarray  # (ny, nx)
    abs_vorticity_b: np.ndarray
    grad_abs_vorticity_x_a: np.ndarray  # (ny, nx)
    grad_abs_vorticity_y_a: np.ndarray
    grad_abs_vorticity_x_b: np.ndarray
    grad_abs_vorticity_y_b: np.ndarray


class Scratch(NamedTuple):
    """Work arrays of the step (`allocate_scratch`); nothing in them carries from call to call."""

    increments: np.ndarray  # (2k, N): a step's g dW and the next one's
    predicted: np.ndarray  # (5, N) the Heun predictor X~, then the corrector
    drift0: np.ndarray  # (model.N_DRIFT_ROWS, N) at the state
    drift1: np.ndarray  # ... and at X~
    pulse: np.ndarray  # (N,) bell pulses at the state
    pulse_next: np.ndarray  # ... and at X~
    repulsion: np.ndarray  # (model.REPULSION_ROWS, N)
    chunk_counts: np.ndarray  # (3, chunk_count(N)) int64: each chunk's report
    source: np.ndarray  # (ny, nx) a step's deposits
    kernel_x: np.ndarray  # (nx,) the deposit kernel's factors
    kernel_y: np.ndarray  # (ny,)
    u_mix: np.ndarray  # (ny, nx + 1) the flow blended in time
    v_mix: np.ndarray  # (ny + 1, nx)
    abs_vorticity_mix: np.ndarray  # (ny, nx)
    grad_abs_vorticity_x_mix: np.ndarray
    grad_abs_vorticity_y_mix: np.ndarray
    flux_x: np.ndarray  # (ny, nx + 1) the tracer's face fluxes
    flux_y: np.ndarray  # (ny + 1, nx)
    field_cell_count: np.ndarray  # (nx ny + 1,) int64: `field_cell_order`'s


def coefficients(cfg: Config, seed: int) -> Coefficients:
    """The step's coefficients of a config and a seed."""
    p = model.pack(cfg)
    rows, amplitude = noise_rows(model.diffusion(cfg), cfg.run.dt)
    tr = cfg.tracer
    return Coefficients(p, model.affine(p), model.wall_torque(p), rows, amplitude,
                        philox.key(seed), tr.r_s, tr.deposit_cutoff * tr.r_s, tr.c_phi, tr.d_phi,
                        tr.gamma)


def tank(grid: Grid) -> Tank:
    return Tank(grid.dx, grid.size, grid.solid, grid.interior, grid.corner_masks, grid.stencil)


def allocate(agents: np.ndarray, grid: Grid, coefficients: Coefficients
             ) -> tuple[Swarm, TracerFields, NeighborList, Scratch]:
    """Everything `advance` keeps for the agents ``agents`` (5, N) (taken, not copied, if
    C-contiguous float64) in ``grid``: the swarm, phi = 0, an empty Verlet list and the
    scratch."""
    agents = np.ascontiguousarray(agents, dtype=np.float64)
    n = agents.shape[1]
    swarm = Swarm(agents, np.zeros_like(agents), np.arange(n, dtype=np.int64),
                  np.zeros(n, np.int64))
    fields = TracerFields(*(np.zeros((grid.ny, grid.nx)) for _ in range(3)))
    lists = NeighborList.allocate(n, grid.size, float(coefficients.params[P_RI]))
    return swarm, fields, lists, allocate_scratch(n, grid, coefficients.noise_rows.size)


def memory_estimate(n_agents: int, grid: Grid, coefficients: Coefficients) -> int:
    """Bytes `allocate` and a run take for N agents in ``grid``: the swarm and its initial
    draw, the scratch, the cell list, a frame's copy of the state, the tracer fields and
    their scratch, and a neighbour list with room for twice the pairs of N agents spread
    uniformly over the tank (denser swarms grow it at run time)."""
    n, cells = int(n_agents), grid.nx * grid.ny
    table = 1 << max(int(np.ceil(np.log2(max(2 * n, 1)))), 0)
    per_agent_words = (2 * model.N_VARS + 2  # swarm: state, increments, two index rows
                       + model.N_VARS  # the frame's copy
                       + 2 * coefficients.noise_rows.size + model.N_VARS
                       + 2 * model.N_DRIFT_ROWS + 2 + model.REPULSION_ROWS  # scratch
                       + 4 + 4)  # cell list and the list's per-agent rows
    reach = float(coefficients.params[P_RI]) * (1 + SKIN_FRACTIONS[0])
    pairs = 0.5 * n * n * math.pi * reach**2 / grid.size**2
    capacity = max(4 * n + 64, 2 * pairs)
    return int(8 * (n * per_agent_words + 2 * table + 13 * cells) + 8 * capacity)


def allocate_scratch(n_agents: int, grid: Grid, n_noise_rows: int) -> Scratch:
    """The scratch of N agents in ``grid`` with k = ``n_noise_rows`` noisy rows."""
    n, nx, ny = n_agents, grid.nx, grid.ny
    return Scratch(
        np.zeros((2 * n_noise_rows, n)), np.zeros((model.N_VARS, n)),
        np.zeros((model.N_DRIFT_ROWS, n)), np.zeros((model.N_DRIFT_ROWS, n)), np.zeros(n),
        np.zeros(n), np.zeros((model.REPULSION_ROWS, n)),
        np.zeros((3, chunk_count(n)), np.int64), np.zeros((ny, nx)), np.zeros(nx),
        np.zeros(ny), np.zeros((ny, nx + 1)), np.zeros((ny + 1, nx)), np.zeros((ny, nx)),
        np.zeros((ny, nx)), np.zeros((ny, nx)), np.zeros((ny, nx + 1)), np.zeros((ny + 1, nx)),
        np.zeros(nx * ny + 1, np.int64))


def plain_tuples(coefficients: Coefficients, tank: Tank, swarm: Swarm, fields: TracerFields,
                 flow: FlowPair, lists: NeighborList, scratch: Scratch) -> tuple[tuple, ...]:
    """`advance`'s tuple arguments as plain tuples, as `Simulation` passes them: numba's
    dispatcher types a named tuple several times slower than a plain one, at every call."""
    return (tuple(coefficients), tuple(tank), tuple(swarm), tuple(fields), tuple(flow),
            (tuple(lists.cells), *lists[1:]), tuple(scratch))


def flow_pair(moving: bool, a, b) -> FlowPair:
    """The `FlowPair` of two flow snapshots (``time``, ``u``, ``v``, ``abs_vorticity``,
    ``grad_abs_vorticity_x``, ``grad_abs_vorticity_y``)."""
    return FlowPair(moving, a.time, b.time, a.u, a.v, b.u, b.v, a.abs_vorticity,
                    b.abs_vorticity, a.grad_abs_vorticity_x, a.grad_abs_vorticity_y,
                    b.grad_abs_vorticity_x, b.grad_abs_vorticity_y)


def _advance(n_steps, dt, t0, step0, coefficients, tank, swarm, fields, flow, lists, scratch,
             counters):
    """Advance ``swarm.agents`` (5, N) and ``fields`` in place by ``n_steps`` steps of ``dt``
    from time ``t0`` (step number ``step0``), with the ``coefficients``, in the ``tank``, in
    the ``flow`` (a `FlowPair`), with the Verlet list ``lists`` (a `NeighborList`) and the
    ``scratch``. ``counters`` (3,) int64 accumulates [bell closures, wall resets,
    neighbour-list builds].

    The agents are stepped in ``swarm.slots``, their storage: slot s holds agent
    ``slot_agent[s]`` (``agent_slot`` is scratch for the inverse). Now and then, at a list
    build that starts a step, the slots are put in spatial order (HOOMD's spatial sorting:
    by field-grid cell, then cell-list cell, `field_cell_order`), so that the neighbour
    search, the repulsion and the field lookups walk memory in order (field cells first: a
    large tank's hashed buckets interleave distant regions). The order persists from call to
    call (the caller keeps the swarm), so results do not depend on how a run is cut into
    calls, and each agent draws the same noise wherever it is stored.

    Each Heun stage is the repulsion over the whole swarm, then the rest of the stage chunk
    by chunk of slots (`_predictor_chunk`, `_corrector_chunk`): each agent's terms are its
    own, so the result does not depend on the chunks, nor on the threads that share them out
    in `advance_threaded`.

    Each step draws its Wiener increments g dW of the ``noise_rows`` (k,) into the first k
    rows of ``scratch.increments`` (2k, N), with g sqrt(dt) = ``noise_amplitude`` (k,),
    counter-based under the ``noise_key`` by the step's number (`draw_increments`, which at
    even steps leaves the next step's in the last k rows).

    The flow is linear in time between snapshots a and b; outside [time_a, time_b] it is
    held at the nearer one.

    Returns (steps done, pairs needed): when the Verlet list outgrows ``lists.pairs`` the
    loop stops before the step and reports the size needed; the caller grows the list
    (`NeighborList.grow`) and calls again (nothing of the unfinished step has been
    applied).

    The tuples are unpacked by position, so plain tuples in the fields' order do as well
    (`plain_tuples`)."""
    (p, affine, wall_torque, noise_rows, noise_amplitude, key, r_s, reach, c_phi, d_phi,
     gamma) = coefficients
    dx, size, solid, interior, corner_masks, stencil = tank
    agents, state, slot_agent, agent_slot = swarm
    tracer, tracer_gx, tracer_gy = fields
    (has_flow, t_a, t_b, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b,
     gcy_b) = flow
    cells, search, nbr_pairs, nbr_count, nbr_members, member_of, ref_x, ref_y = lists
    table_size, bucket_start, cursor, order, sorted_x, sorted_y, bucket_of = cells
    (increments, predicted, drift0, drift1, pulse, pulse_next, work, chunk_counts, source,
     kernel_x, kernel_y, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix, flux_x, flux_y,
     sort_count) = scratch
    n = state.shape[1]
    n_chunks = chunk_counts.shape[1]
    ny = tracer.shape[0]
    row_chunks = min(ny, tracer.size // ROW_CHUNK_CELLS + 1)
    take_slots(agents, slot_agent, state, agent_slot)
    decay = math.exp(-gamma * dt)
    span = t_b - t_a
    skin2 = search[HALF_SKIN] * search[HALF_SKIN]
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
        # The increments of an odd step were drawn with the even one before it, in this call.
        draw = step == 0 or (step0 + step) % 2 == 0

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
        repulsion(state[X], state[Y], p[P_RI], nbr_pairs, nbr_count, nbr_members, work)
        for c in nb.prange(n_chunks):
            lo, hi = _chunk_bounds(c, n_chunks, n)
            chunk_counts[0, c] = _predictor_chunk(
                lo, hi, draw, key, step0 + step, noise_amplitude, increments, slot_agent,
                state, pulse, work, drift0, p, dx, corner_masks, wall_torque, tracer,
                tracer_gx, tracer_gy, has_flow, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix,
                affine, dt, noise_rows, predicted, pulse_next, size, solid, interior, ref_x,
                ref_y, skin2)
        stale = chunk_counts[0].any()
        if stale:
            needed = _rebuild(predicted[X], predicted[Y], search, p[P_RI], size, table_size,
                              bucket_start, cursor, order, sorted_x, sorted_y, bucket_of,
                              nbr_pairs, nbr_count, nbr_members, member_of, ref_x, ref_y,
                              counters)
            if needed > nbr_pairs.shape[1]:
                put_slots(state, slot_agent, agents)
                return step, needed
            skin2 = search[HALF_SKIN] * search[HALF_SKIN]
        if has_flow:  # ... and at t + dt
            _blend_flow(w1, u_a, v_a, u_b, v_b, absc_a, absc_b, gcx_a, gcy_a, gcx_b, gcy_b,
                        u_mix, v_mix, absc_mix, gcx_mix, gcy_mix)
        repulsion(predicted[X], predicted[Y], p[P_RI], nbr_pairs, nbr_count, nbr_members,
                  work)
        for c in nb.prange(n_chunks):
            lo, hi = _chunk_bounds(c, n_chunks, n)
            _corrector_chunk(
                lo, hi, chunk_counts[:, c], increments, state, predicted, pulse_next, work,
                drift0, drift1, p, dx, corner_masks, wall_torque, tracer, tracer_gx,
                tracer_gy, has_flow, u_mix, v_mix, absc_mix, gcx_mix, gcy_mix, affine, dt,
                noise_rows, size, solid, interior, ref_x, ref_y, skin2)
        stale = chunk_counts[0].any()
        counters[1] += chunk_counts[1].sum()
        closures = chunk_counts[2].sum()
        if closures > 0 and c_phi > 0.0:  # in slot order, as the closures' count is
            bell_new = predicted[BELL]
            for j in range(n):
                if bell_new[j] >= TWO_PI:
                    deposit(state[X, j], state[Y, j], dx, r_s, reach, c_phi, solid, source,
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
        if row_chunks == 1:
            transport(tracer, solid, u_mix, v_mix, has_flow, d_phi, decay, dx, dt, flux_x,
                      flux_y)
            gradient(tracer, stencil, tracer_gx, tracer_gy, 0, ny)
        else:  # a large grid: by rows, each loop waiting for the one before
            for c in nb.prange(row_chunks):
                lo, hi = _chunk_bounds(c, row_chunks, ny)
                transport_fluxes(tracer, solid, u_mix, v_mix, has_flow, d_phi, dx, flux_x,
                                 flux_y, lo, hi)
            for c in nb.prange(row_chunks):
                lo, hi = _chunk_bounds(c, row_chunks, ny)
                transport_update(tracer, solid, flux_x, flux_y, decay, dx, dt, lo, hi)
            for c in nb.prange(row_chunks):
                lo, hi = _chunk_bounds(c, row_chunks, ny)
                gradient(tracer, stencil, tracer_gx, tracer_gy, lo, hi)
        search[SERVED] += 1.0
    put_slots(state, slot_agent, agents)
    return n_steps, 0


def _threaded_copy(func):
    """``func`` under its own name: numba keys its cache by a function's name and bytecode,
    not by its flags, so a threaded build of the same function would overwrite the serial
    one's cache entry (and be loaded in its place)."""
    copy = types.FunctionType(func.__code__, func.__globals__, func.__name__ + "_threaded",
                              func.__defaults__, func.__closure__)
    copy.__qualname__ = func.__qualname__ + "_threaded"
    copy.__doc__ = func.__doc__
    return copy


# The same loop twice: ``advance`` runs the chunks one after the other (nb.prange is range
# there), ``advance_threaded`` shares them out to numba's threads. Each step launches the
# threads twice, some microseconds: below THREADED_FROM agents one core is as fast (the
# benchmark's both-cores series). Which one runs is `jelly_sim_node.step_kernels`' choice.
THREADED_FROM = 8192
advance = nb.njit(cache=True, error_model="numpy", fastmath=False)(_advance)
advance_threaded = nb.njit(cache=True, error_model="numpy", fastmath=False,
                           parallel=True)(_threaded_copy(_advance))


@nb.njit(cache=True, error_model="numpy", inline="always")
def _chunk_bounds(c, n_chunks, n):
    return c * n // n_chunks, (c + 1) * n // n_chunks


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _predictor_chunk(lo, hi, draw, key, step, noise_amplitude, increments, slot_agent, state,
                     pulse, repelled, drift0, p, dx, corner_masks, wall_torque, tracer,
                     tracer_gx, tracer_gy, has_flow, u, v, absc, gcx, gcy, affine, dt,
                     noise_rows, predicted, pulse_next, size, solid, interior, ref_x, ref_y,
                     skin2):
    """The predictor of slots [lo, hi): the step's increments (drawn, or those the step before
    left ahead), the drift at the state, X~ into ``predicted``, its wall reset and the pulses
    at X~. Returns whether a position left its Verlet skin. (The kernels take the whole
    arrays and the range: numba compiles a 2-D slice's rows as strided, without SIMD.)"""
    # The drift's scratch, its own in each chunk: the allocator hands back the same few KB,
    # still in L1, at every call.
    block = np.empty(BLOCK_SIZE)
    k = noise_rows.shape[0]
    current, ahead = increments[:k], increments[k:]
    if draw:
        draw_increments(key, step, noise_amplitude, current, slot_agent, ahead, lo, hi)
    else:
        for r in range(k):
            current[r, lo:hi] = ahead[r, lo:hi]
    drift(state, pulse, repelled, block, drift0, p, dx, corner_masks, wall_torque, tracer,
          tracer_gx, tracer_gy, has_flow, u, v, absc, gcx, gcy, lo, hi)
    predict(state, drift0, affine, dt, noise_rows, current, predicted, lo, hi)
    stale = _reset_moves(state, predicted, dx, size, solid, interior, ref_x, ref_y, skin2,
                         lo, hi)[0]
    bell_pulses(predicted[BELL, lo:hi], p[P_JV], pulse_next[lo:hi])
    return stale


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _corrector_chunk(lo, hi, report, increments, state, predicted, pulse_next, repelled,
                     drift0, drift1, p, dx, corner_masks, wall_torque, tracer, tracer_gx,
                     tracer_gy, has_flow, u, v, absc, gcx, gcy, affine, dt, noise_rows, size,
                     solid, interior, ref_x, ref_y, skin2):
    """The corrector of slots [lo, hi): the drift at X~, the corrected state into
    ``predicted`` (no longer needed), then onto the state with the wall reset (which needs
    the old position), wrapped angles and the bell closures. ``report`` (3,) gets [left the
    skin, wall resets, bell closures]."""
    block = np.empty(BLOCK_SIZE)
    drift(predicted, pulse_next, repelled, block, drift1, p, dx, corner_masks, wall_torque,
          tracer, tracer_gx, tracer_gy, has_flow, u, v, absc, gcx, gcy, lo, hi)
    correct(state, drift0, drift1, predicted, affine, dt, noise_rows,
            increments[:noise_rows.shape[0]], predicted, lo, hi)
    stale, resets = _reset_moves(state, predicted, dx, size, solid, interior, ref_x, ref_y,
                                 skin2, lo, hi)
    report[0] = stale
    report[1] = resets
    report[2] = _take_corrected(predicted, state, lo, hi)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _reset_moves(state, moved, dx, size, solid, interior, ref_x, ref_y, skin2, lo, hi):
    """The wall reset (`reset_into_fluid`) of the moves of agents [lo, hi) from ``state`` to
    ``moved``, applied to ``moved``. Returns whether a position left its Verlet skin
    (`outside_skin`) and the number of resets.

    A SIMD loop settles the moves that end inside the grid's open interior (all of them, away
    from the walls) with two comparisons per axis; a second loop, only if some did not,
    gives those the full test."""
    xs, ys = moved[X, lo:hi], moved[Y, lo:hi]
    ref_x, ref_y = ref_x[lo:hi], ref_y[lo:hi]
    stale = False
    near = 0
    for j in range(xs.shape[0]):
        x, y = xs[j], ys[j]
        inside = in_open_interior(x, y, interior)
        near += not inside
        stale |= inside & outside_skin(x, y, ref_x[j], ref_y[j], skin2)
    resets = 0
    if near == 0:
        return stale, resets
    x_from, y_from = state[X, lo:hi], state[Y, lo:hi]
    for j in range(xs.shape[0]):
        x, y = xs[j], ys[j]
        if not in_open_interior(x, y, interior):
            x, y, was_reset = reset_into_fluid(x_from[j], y_from[j], x, y, dx, size, solid)
            xs[j] = x
            ys[j] = y
            resets += was_reset
            stale |= outside_skin(x, y, ref_x[j], ref_y[j], skin2)
    return stale, resets


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _take_corrected(corrected, state, lo, hi):
    """The corrected agents [lo, hi) onto ``state``, headings wrapped into [-pi, pi] and bell
    phases into [0, 2 pi); returns the bell closures, the crossings of varphi = 0 mod 2 pi
    (the phases still >= 2 pi in ``corrected``). Branch-free row loops (SIMD)."""
    for v in (X, Y, NOISE):
        state[v, lo:hi] = corrected[v, lo:hi]
    theta_in, theta_out = corrected[THETA, lo:hi], state[THETA, lo:hi]
    for j in range(theta_in.shape[0]):
        theta = theta_in[j]
        wrapped = theta - TWO_PI * np.floor((theta + math.pi) / TWO_PI)
        theta_out[j] = wrapped if (theta > math.pi) | (theta < -math.pi) else theta
    bell_in, bell_out = corrected[BELL, lo:hi], state[BELL, lo:hi]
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
