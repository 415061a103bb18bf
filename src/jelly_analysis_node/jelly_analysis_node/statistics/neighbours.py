"""The neighbours of one frame, found once and shared by every measure: the k nearest
(one KD-tree query) and the Delaunay triangulation (one, on a helper thread)."""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from functools import lru_cache

# pykdtree parallelises its queries with OpenMP over all cores unless told otherwise; a frame
# is one task (the sweep's workers and the triangulation thread already fill the cores), as
# with cKDTree's default workers=1. Set before OpenMP starts, i.e. before the import.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numba as nb
import numpy as np
from pykdtree.kdtree import KDTree
from scipy.spatial import Delaunay, QhullError, cKDTree

N_NEAREST = 6  # n of R_n
M_NEAREST = 24  # m of Hex_m


@lru_cache(maxsize=1)
def _triangulator() -> ThreadPoolExecutor:
    """The one helper thread that triangulates frames (made on first use)."""
    return ThreadPoolExecutor(1, thread_name_prefix="delaunay")


class FrameNeighbours:
    """The neighbours of one frame, found once and shared by all measures.

    Args:
        positions: (N, 2) agent positions [m]; rows with a NaN/inf coordinate are lost tracks,
            excluded from every measure and counted in ``n_missing``.
        k_nearest: how many nearest neighbours one ``cKDTree`` query fetches; measures may use
            any k <= k_nearest. Capped at n_agents - 1.
        triangulate: start the Delaunay triangulation at once, on a helper thread, while
            this thread runs the nearest-neighbour query (Qhull releases the GIL: on two
            cores a frame costs the longer of the two, not their sum). Without it the
            triangulation is made on first use, in the calling thread.

    Internally the valid agents are kept in the tree's spatial order (better cache locality
    for the query and the triangulation); ``agent_of_point`` maps back to input rows and
    :meth:`to_agents` scatters per-point results to (N,) arrays with NaN for lost tracks.
    """

    def __init__(self, positions: np.ndarray, k_nearest: int = M_NEAREST,
                 triangulate: bool = False) -> None:
        positions = np.asarray(positions, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError(f"positions must have shape (N, 2), got {positions.shape}")
        if k_nearest < 1:
            raise ValueError(f"k_nearest must be >= 1, got {k_nearest}")
        self.n_total = positions.shape[0]
        finite = np.isfinite(positions).all(axis=1)
        if finite.all():  # the usual frame: no copy, no index
            valid_rows, valid = np.arange(self.n_total), positions
        else:
            valid_rows = np.flatnonzero(finite)
            valid = positions[valid_rows]
        self.n_agents = valid_rows.size
        self.n_missing = self.n_total - self.n_agents
        self._tree = cKDTree(valid)
        order = self._tree.indices
        self.points = valid[order]  # (P, 2), tree order
        self.x = np.ascontiguousarray(self.points[:, 0])
        self.y = np.ascontiguousarray(self.points[:, 1])
        self._cache: dict[str, object] = {}
        self._triangulation: Future | None = None
        if triangulate:
            self._triangulation = _triangulator().submit(self._triangulate)
        self.agent_of_point = valid_rows[order]
        self.k_nearest = int(min(k_nearest, max(self.n_agents - 1, 0)))
        self._nearest_distance, self._nearest_index = self._query_nearest()

    # -- nearest neighbours -----------------------------------------------------------------
    def _query_nearest(self) -> tuple[np.ndarray, np.ndarray]:
        k = self.k_nearest
        if k == 0:
            return np.empty((self.n_agents, 0)), np.empty((self.n_agents, 0), dtype=np.intp)
        distance, index = KDTree(self.points).query(self.points, k=k + 1)
        index = index.astype(np.intp)
        # The point itself is column 0 unless a coincident agent was returned first.
        rows = np.arange(self.n_agents)
        for r in np.flatnonzero(index[:, 0] != rows):
            c = np.flatnonzero(index[r] == r)
            if c.size:
                index[r, [0, c[0]]] = index[r, [c[0], 0]]
        return distance[:, 1:], index[:, 1:]  # views: copying costs more than strides

    def nearest(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Distances [m] (P, k') and point indices (P, k') of the k nearest neighbours of
        every point, nearest first; k' = min(k, P - 1). k must not exceed ``k_nearest``
        unless there are fewer agents than that."""
        if k > self.k_nearest and self.k_nearest < self.n_agents - 1:
            raise ValueError(f"asked for {k} neighbours, the query fetched {self.k_nearest}")
        return self._nearest_distance[:, :k], self._nearest_index[:, :k]

    @property
    def nearest_distance(self) -> np.ndarray:
        """(P,) distance to the nearest other agent [m] (NaN if alone)."""
        if self.k_nearest == 0:
            return np.full(self.n_agents, np.nan)
        return self._nearest_distance[:, 0]

    # -- Delaunay (Voronoi) neighbours ------------------------------------------------------
    def delaunay_edges(self) -> np.ndarray:
        """(E, 2) point pairs joined in the Delaunay triangulation, each edge once.

        Qhull runs with joggled input ('QJ'): the output is always simplicial and every
        agent, even a coincident one, is a vertex; it is also faster than the default
        merging. Collinear frames (and P = 2) fall back to the 1-D Delaunay graph: each
        agent linked to its neighbours along the line."""
        if self._triangulation is None:
            self._triangulation = Future()
            self._triangulation.set_result(self._triangulate())
        return self._triangulation.result()

    def _triangulate(self) -> np.ndarray:
        p = self.n_agents
        if p < 2:
            return np.empty((0, 2), dtype=np.intp)
        centred = self.points - self.points.mean(axis=0)
        scatter = centred.T @ centred
        # Collinear when the smaller principal variance vanishes: det << trace^2.
        flat = np.linalg.det(scatter) <= 1e-20 * np.trace(scatter) ** 2
        if p >= 3 and not flat:
            try:
                tri = Delaunay(self.points, qhull_options="QJ")
            except QhullError:
                pass
            else:
                edges = np.empty((3 * tri.simplices.shape[0], 2), dtype=np.intp)
                return edges[:_unique_triangle_edges(tri.simplices, tri.neighbors, edges)]
        axis = np.linalg.eigh(scatter)[1][:, -1]
        line = np.argsort(centred @ axis, kind="stable")
        return np.stack([line[:-1], line[1:]], axis=1)

    # -- cluster links ----------------------------------------------------------------------
    def cluster_links(self, radius: float, method: str = "auto") -> tuple[np.ndarray, np.ndarray]:
        """Point pairs (i, j) closer than ``radius`` [m] whose graph has the same connected
        components as the graph of all such pairs.

        ``method="delaunay"``: the Delaunay edges shorter than ``radius``. Exact, because the
        Euclidean minimum spanning tree is a subgraph of the Delaunay triangulation, and two
        agents joined by a chain of links < R_c are joined on that tree by edges no longer
        than the chain's longest. ``"nearest"``: all pairs, from the shared k-nearest lists
        and, between two dense points (whose k-th neighbour is closer than ``radius``, so
        that their lists may be incomplete), from a pair query on a tree of the dense points
        alone: a pair with one point not dense is in that point's list. ``"auto"`` takes the
        triangulation if it is already made, the nearest lists otherwise."""
        distance, index = self._nearest_distance, self._nearest_index
        complete = self.k_nearest == 0 or self.k_nearest >= self.n_agents - 1
        dense = (np.empty(0, dtype=np.intp) if complete
                 else np.flatnonzero(distance[:, -1] < radius))
        if method == "auto":
            method = "delaunay" if self._triangulation is not None else "nearest"
        if method == "delaunay":
            edges = self.delaunay_edges()
            bond = self.points[edges[:, 1]] - self.points[edges[:, 0]]
            short = np.einsum("ij,ij->i", bond, bond) < radius * radius
            return edges[short, 0], edges[short, 1]
        if method != "nearest":
            raise ValueError(f"method must be 'auto', 'delaunay' or 'nearest', got {method!r}")
        close = distance < radius
        src = [np.nonzero(close)[0]]
        dst = [index[close]]
        if dense.size > 1:
            pairs = cKDTree(self.points[dense]).query_pairs(radius, output_type="ndarray")
            i, j = dense[pairs[:, 0]], dense[pairs[:, 1]]
            bond = self.points[i] - self.points[j]
            keep = np.einsum("ij,ij->i", bond, bond) < radius * radius  # the pair query has <=
            src.append(i[keep])
            dst.append(j[keep])
        return np.concatenate(src), np.concatenate(dst)

    # -- helpers -----------------------------------------------------------------------------
    def to_agents(self, per_point: np.ndarray, fill: complex = np.nan) -> np.ndarray:
        """Scatter a (P, ...) per-point array to (N, ...) in input row order, ``fill`` for
        lost tracks."""
        per_point = np.asarray(per_point)
        out = np.full((self.n_total, *per_point.shape[1:]), fill, dtype=per_point.dtype)
        out[self.agent_of_point] = per_point
        return out


@nb.njit(cache=True, fastmath=False)
def _unique_triangle_edges(simplices, neighbours, edges):
    """Write each edge of a triangulation once into ``edges`` (3T, 2); return the count.

    Edge k of triangle t is opposite its vertex k; it is shared with triangle
    ``neighbours[t, k]`` (-1 on the hull) and kept by the lower-numbered of the two."""
    count = 0
    for t in range(simplices.shape[0]):
        for k in range(3):
            across = neighbours[t, k]
            if across == -1 or across > t:
                edges[count, 0] = simplices[t, (k + 1) % 3]
                edges[count, 1] = simplices[t, (k + 2) % 3]
                count += 1
    return count
