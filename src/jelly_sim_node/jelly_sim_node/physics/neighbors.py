"""Neighbour search for the short-range repulsion, O(N): Verlet lists built from cell lists.

A Verlet list holds every pair of agents within ``R_i + skin`` at the time it was built (the
reference positions), once (found from the lower agent index): a half list, each pair's force
computed once and given to both. It is one flat list of pairs over its members, the agents
with a listed neighbour, rather than one list per agent, so that sparse swarms cost next to
nothing per agent. While no agent has moved more than skin / 2 from its reference, every
pair closer than R_i is in the list, so the list is exact; it is rebuilt as soon as one
agent moves further (checked before every drift evaluation, predictor included). Agents
move ~1.5 mm per step, so a list serves ~10-80 steps; the skin is chosen at each build
(`retune`).

The lists are built with a cell list: cells of edge ``2 (R_i + skin)``, so the disc around an
agent overlaps at most the 2 x 2 block of cells nearest to it. Cells are hashed into a table
of ~2N buckets (a power of two), so memory stays O(N) whatever the tank size. Agents are
counting-sorted by bucket (in index order within one) and the pairs listed in that order, so
sums over them run in a fixed order (bit-reproducible runs).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np


class CellList(NamedTuple):
    """Preallocated buffers of a cell list for N agents (the cell edge is the search's)."""

    table_size: int
    bucket_start: np.ndarray  # (table_size + 1,) int64: bucket b is [start[b], start[b+1])
    cursor: np.ndarray  # (table_size,) scratch
    order: np.ndarray  # (N,) agent index, sorted by bucket
    sorted_x: np.ndarray  # (N,)
    sorted_y: np.ndarray  # (N,)
    bucket_of: np.ndarray  # (N,) scratch

    @classmethod
    def allocate(cls, n_agents: int) -> CellList:
        # A power of two, so the hash is a bit mask. Cells of a 2 x 2 block that share a
        # bucket are visited once (see `build_neighbor_list`).
        table = 1 << int(np.ceil(np.log2(2 * n_agents)))
        return cls(table, np.zeros(table + 1, np.int64), np.zeros(table, np.int64),
                   np.zeros(n_agents, np.int64), np.zeros(n_agents), np.zeros(n_agents),
                   np.zeros(n_agents, np.int64))


@nb.njit(cache=True, error_model="numpy", inline="always")
def bucket(cx, cy, cells_x, table_size):
    return (cy * cells_x + cx) & (table_size - 1)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def build_cell_list(x, y, cell_size, cells_x, table_size, bucket_start, cursor, order,
                    sorted_x, sorted_y, bucket_of):
    """Counting sort of agents by hashed cell; agents stay in index order within a bucket,
    so neighbour sums are evaluated in a fixed order (bit-reproducible runs).
    Positions must be inside the tank (>= 0)."""
    n = x.shape[0]
    bucket_start[:] = 0
    for j in range(n):
        b = bucket(int(x[j] / cell_size), int(y[j] / cell_size), cells_x, table_size)
        bucket_of[j] = b
        bucket_start[b + 1] += 1
    for b in range(table_size):
        bucket_start[b + 1] += bucket_start[b]
        cursor[b] = bucket_start[b]
    for j in range(n):
        b = bucket_of[j]
        k = cursor[b]
        cursor[b] += 1
        order[k] = j
        sorted_x[k] = x[j]
        sorted_y[k] = y[j]


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def field_cell_order(x, y, dx, nx, ny, count, cell_order, order):
    """``order`` (N,): the agents' storage slots sorted by the cell of the field grid (edge
    ``dx``, ny x nx, row by row) their position is in, and within one in ``cell_order`` (the
    order of a fresh cell list: `build_cell_list`); a stable counting sort, ``count``
    (nx ny + 1,) is scratch. Consecutive agents then read the same few rows of the tracer and
    flow fields, and hold most of their neighbours: the cell list alone would interleave
    distant parts of a large tank, whose cells share its hashed buckets."""
    count[:] = 0
    for j in range(x.shape[0]):
        count[_field_cell(x[j], y[j], dx, nx, ny) + 1] += 1
    for c in range(nx * ny):
        count[c + 1] += count[c]
    for k in range(cell_order.shape[0]):
        j = cell_order[k]
        c = _field_cell(x[j], y[j], dx, nx, ny)
        order[count[c]] = j
        count[c] += 1


@nb.njit(cache=True, error_model="numpy", inline="always")
def _field_cell(x, y, dx, nx, ny):
    """The row-major index of the cell holding (x, y), clamped to the grid; a NaN position
    (a run gone bad, stopped at its next frame) gives the last cell, never an index
    outside the table."""
    return _clamped_cell(y / dx, ny) * nx + _clamped_cell(x / dx, nx)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _clamped_cell(f, n):
    return int(max(0.0, min(n - 1.0, f)))  # min(n - 1, NaN) is n - 1


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def sort_slots(order, state, pulse, increments, slot_agent, agent_slot, scratch,
               int_scratch):
    """Put the agents' storage slots in the order ``order`` (`field_cell_order`): slot s of
    ``state`` (5, N), ``pulse`` (N,), ``increments`` (k, N) and ``slot_agent`` takes slot
    order[s]'s contents; ``agent_slot`` is updated to match. ``scratch`` (>= 5, N) and
    ``int_scratch`` (N,) are scratch. Agents move a few mm per step and cells are tens of
    cm wide, so after the first sort ``order`` is nearly the identity and this is nearly a
    copy."""
    n = order.shape[0]
    _permute_rows(state, order, scratch)
    _permute_rows(pulse.reshape(1, n), order, scratch)
    _permute_rows(increments, order, scratch)
    for s in range(n):
        int_scratch[s] = slot_agent[order[s]]
    for s in range(n):
        slot_agent[s] = int_scratch[s]
        agent_slot[int_scratch[s]] = s


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def _permute_rows(a, order, scratch):
    for r in range(a.shape[0]):
        row, tmp = a[r], scratch[r]
        for s in range(order.shape[0]):
            tmp[s] = row[order[s]]
        row[:] = tmp[:order.shape[0]]


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def take_slots(agents, slot_agent, state, agent_slot):
    """state[:, s] = agents[:, slot_agent[s]] (agents in agent order into their slots); also
    fills the inverse map ``agent_slot``."""
    for s in range(slot_agent.shape[0]):
        agent_slot[slot_agent[s]] = s
    for v in range(state.shape[0]):
        row, src = state[v], agents[v]
        for s in range(slot_agent.shape[0]):
            row[s] = src[slot_agent[s]]


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def put_slots(state, slot_agent, agents):
    """agents[:, slot_agent[s]] = state[:, s]: back into agent order."""
    for v in range(state.shape[0]):
        row, dst = state[v], agents[v]
        for s in range(slot_agent.shape[0]):
            dst[slot_agent[s]] = row[s]


# The skins a list may have, as fractions of R_i: a longer list against fewer rebuilds.
SKIN_FRACTIONS = (0.3, 0.4, 0.5, 0.6, 0.8)
# `retune`'s relative costs: a listed pair for one step (two visits in the repulsion) against
# one agent of a list build (cell sort and search), in units of a pair; the optimum is flat
# in it (benchmarks/results.json).
PAIR_STEP_COST = 1.0
AGENT_BUILD_COST = 20.0
# The search parameters of the current list, `NeighborList.search`.
RADIUS, HALF_SKIN, CELL_SIZE, CELLS_X, SERVED = range(5)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def set_skin(search, interaction_radius, skin, size):
    """``search`` for lists of the given skin: radius R_i + skin, cells of twice that edge
    (the disc around an agent then lies in the 2 x 2 cells nearest to it)."""
    radius = interaction_radius + skin
    search[RADIUS] = radius
    search[HALF_SKIN] = 0.5 * skin
    search[CELL_SIZE] = 2.0 * radius
    search[CELLS_X] = math.ceil(size / (2.0 * radius)) + 1.0


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def retune(search, listed, n_agents, interaction_radius, size):
    """Choose the skin of the list about to be built, from the one it replaces: ``listed``
    pairs that served ``search[SERVED]`` steps. The listed pairs are taken to grow as the
    area of the search disc and the lifetime as the skin; the skin of SKIN_FRACTIONS with
    the least cost per step wins. A sparse swarm gets long lists (pairs cost next to
    nothing), a crowded or clustered one short ones. HOOMD tunes its buffer by timing runs;
    a model of the cost instead keeps runs bit-reproducible."""
    served = search[SERVED]
    search[SERVED] = 0.0
    if served <= 0.0:  # the first list, or two builds in one step
        return
    skin_now = search[RADIUS] - interaction_radius
    best = np.inf
    choice = skin_now
    for fraction in SKIN_FRACTIONS:
        skin = fraction * interaction_radius
        pairs = listed * ((interaction_radius + skin) / search[RADIUS]) ** 2
        lifetime = served * skin / skin_now
        cost = PAIR_STEP_COST * pairs + AGENT_BUILD_COST * n_agents / lifetime
        if cost < best:
            best = cost
            choice = skin
    set_skin(search, interaction_radius, choice, size)


class NeighborList(NamedTuple):
    """Verlet list as pairs of members: pair k < ``count[0]`` joins members ``pairs[0, k]``
    and ``pairs[1, k]``; member m < ``count[1]`` is agent ``members[m]``. The members are the
    agents with a listed neighbour, numbered in cell order, so the repulsion works on
    compact, spatially ordered copies of their positions (see `model.repulsion`); when more
    than half the agents have one, every agent is a member, numbered as stored
    (``count[1]`` = N), and the repulsion needs no copies.
    ``search`` holds the current list's radius, half skin, cell edge, cells per row and the
    steps it has served (`retune` picks the skin at each build). A named tuple of arrays,
    as the compiled step takes it (`stepper.advance`)."""

    cells: CellList
    search: np.ndarray  # (5,) float64, indexed by RADIUS ... SERVED
    pairs: np.ndarray  # (2, capacity) uint32: half the memory traffic of int64
    count: np.ndarray  # (2,) int64: pairs, members
    members: np.ndarray  # (N,) int64
    member_of: np.ndarray  # (N,) int64 scratch of the build
    ref_x: np.ndarray  # (N,) positions at the last build
    ref_y: np.ndarray

    @classmethod
    def allocate(cls, n_agents: int, size: float, interaction_radius: float) -> NeighborList:
        search = np.zeros(5)
        set_skin(search, interaction_radius, SKIN_FRACTIONS[0] * interaction_radius, size)
        ref = np.full(n_agents, np.inf)  # forces a build at the first check
        capacity = 4 * n_agents + 64
        return cls(CellList.allocate(n_agents), search, np.zeros((2, capacity), np.uint32),
                   np.zeros(2, np.int64), np.zeros(n_agents, np.int64),
                   np.zeros(n_agents, np.int64), ref, ref.copy())

    @property
    def radius(self) -> float:
        return float(self.search[RADIUS])

    @property
    def cell_size(self) -> float:
        return float(self.search[CELL_SIZE])

    @property
    def cells_x(self) -> int:
        return int(self.search[CELLS_X])

    @property
    def capacity(self) -> int:
        return self.pairs.shape[1]

    def grow(self, needed: int) -> NeighborList:
        """This list with room for at least ``needed`` pairs, to be built anew at the next
        check (the other arrays are shared with this one)."""
        capacity = max(2 * needed, 2 * self.capacity)
        self.ref_x[:] = np.inf
        return self._replace(pairs=np.zeros((2, capacity), np.uint32))


@nb.njit(cache=True, error_model="numpy", inline="always")
def outside_skin(x, y, ref_x, ref_y, limit2):
    """True if (x, y) is further than sqrt(``limit2``) from its reference position (the list
    must be rebuilt); also true for the inf reference of a forced build."""
    dx = x - ref_x
    dy = y - ref_y
    return not dx * dx + dy * dy <= limit2


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def build_neighbor_list(x, y, radius, cell_size, cells_x, table_size, bucket_start, cursor,
                        order, sorted_x, sorted_y, bucket_of, pairs, count, members,
                        member_of, ref_x, ref_y):
    """Fill the Verlet list (``pairs``, ``count``, ``members``: see `NeighborList`) for
    positions (x, y). Returns the number of pairs; if it exceeds the capacity nothing valid
    is written (grow and call again)."""
    n = x.shape[0]
    build_cell_list(x, y, cell_size, cells_x, table_size, bucket_start, cursor, order,
                    sorted_x, sorted_y, bucket_of)
    r2max = radius * radius
    capacity = pairs.shape[1]
    listed = 0
    n_members = 0
    member_of[:] = -1
    # Agents in cell order: the buckets scanned by one agent are the next one's, still cached
    # (in index order every agent's scan is a cache miss once N outgrows the cache), and the
    # repulsion then reads the pairs' positions in the same spatial order.
    for s in range(n):
        j = order[s]
        xj = sorted_x[s]
        yj = sorted_y[s]
        fx = xj / cell_size
        fy = yj / cell_size
        cx = int(fx)
        cy = int(fy)
        cx0 = max(cx - 1 if fx - cx < 0.5 else cx, 0)
        cy0 = max(cy - 1 if fy - cy < 0.5 else cy, 0)
        b00 = bucket(cx0, cy0, cells_x, table_size)
        b10 = bucket(cx0 + 1, cy0, cells_x, table_size)
        b01 = bucket(cx0, cy0 + 1, cells_x, table_size)
        b11 = bucket(cx0 + 1, cy0 + 1, cells_x, table_size)
        for q in range(4):
            # Hashed cells of the block may share a bucket: visit each bucket once.
            if q == 0:
                bk = b00
            elif q == 1:
                bk = b10
                if bk == b00:
                    continue
            elif q == 2:
                bk = b01
                if bk == b00 or bk == b10:
                    continue
            else:
                bk = b11
                if bk == b00 or bk == b10 or bk == b01:
                    continue
            # Each pair once, from whichever of its agents comes first in cell order: a
            # bucket is a run of that order, wholly before or after s unless it is s's own,
            # so no candidate is looked at twice.
            for k in range(max(bucket_start[bk], s + 1), bucket_start[bk + 1]):
                k = np.uintp(k)  # unsigned: no negative-index wrap-around in the loop
                other = order[k]
                dx = sorted_x[k] - xj
                dy = sorted_y[k] - yj
                if dx * dx + dy * dy < r2max:
                    if member_of[j] < 0:
                        member_of[j] = n_members
                        members[n_members] = j
                        n_members += 1
                    if member_of[other] < 0:
                        member_of[other] = n_members
                        members[n_members] = other
                        n_members += 1
                    if listed < capacity:
                        pairs[0, listed] = member_of[j]
                        pairs[1, listed] = member_of[other]
                    listed += 1
    if listed <= capacity:
        if 2 * n_members > n:  # crowded: every agent a member, numbered as stored
            for k in range(listed):
                pairs[0, k] = members[pairs[0, k]]
                pairs[1, k] = members[pairs[1, k]]
            for j in range(n):
                members[j] = j
            n_members = n
        count[0] = listed
        count[1] = n_members
        for j in range(n):
            ref_x[j] = x[j]
            ref_y[j] = y[j]
    return listed
