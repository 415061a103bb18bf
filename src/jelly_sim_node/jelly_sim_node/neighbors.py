"""Cell lists for the short-range repulsion: build O(N), query O(1) per agent.

Cells have edge ``2 R_i``, so the disc of radius R_i around an agent overlaps at most the
2 x 2 block of cells nearest to it (4 cells to visit instead of 9). Cells are hashed into a
table of ~2N buckets (a power of two), so memory stays O(N) whatever the tank size.
Agents are counting-sorted by bucket, with sorted copies of their positions for locality.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np


@dataclass
class CellList:
    """Preallocated buffers of a cell list for N agents in a tank of edge ``size``."""

    cell_size: float
    cells_x: int
    table_size: int
    bucket_start: np.ndarray  # (table_size + 1,) int64: bucket b is [start[b], start[b+1])
    cursor: np.ndarray  # (table_size,) scratch
    order: np.ndarray  # (N,) agent index, sorted by bucket
    sorted_x: np.ndarray  # (N,)
    sorted_y: np.ndarray  # (N,)
    bucket_of: np.ndarray  # (N,) scratch

    @classmethod
    def allocate(cls, n_agents: int, size: float, interaction_radius: float) -> CellList:
        cell_size = 2.0 * interaction_radius
        cells_x = int(np.ceil(size / cell_size)) + 1
        # A power of two, so the hash is a bit mask. Cells of a 2 x 2 block that share a
        # bucket are visited once (see model.repulsion).
        wanted = min(cells_x * cells_x, 2 * n_agents)
        table = 1 << int(np.ceil(np.log2(wanted)))
        return cls(cell_size, cells_x, table, np.zeros(table + 1, np.int64),
                   np.zeros(table, np.int64), np.zeros(n_agents, np.int64), np.zeros(n_agents), np.zeros(n_agents),
                   np.zeros(n_agents, np.int64))

    def build(self, x: np.ndarray, y: np.ndarray) -> None:
        build_cell_list(x, y, self.cell_size, self.cells_x, self.table_size, self.bucket_start,
                        self.cursor, self.order, self.sorted_x, self.sorted_y, self.bucket_of)


@nb.njit(cache=True, error_model="numpy", inline="always")
def bucket(cx, cy, cells_x, table_size):
    return (cy * cells_x + cx) & (table_size - 1)


@nb.njit(cache=True, error_model="numpy")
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
