"""Swarm statistics of one frame: the paper's measures (section "Statistical Analysis",
Appendix C; MODEL.md "Statistics").

One :class:`FrameNeighbours` is built per frame and shared by every measure: a single
k-nearest query (k = max(n, m); pykdtree's, faster than ``cKDTree.query`` for k = 25 and
exact alike) serves R_n and Hex_m, and a single Delaunay
triangulation serves the Voronoi variants and the clusters (without the Voronoi variants the
clusters come from the nearest lists instead). :class:`SwarmStatistics` holds the settings
and the tank and turns positions (+ tracer) into a :class:`FrameMetrics`; the measures are also
plain functions on a :class:`FrameNeighbours`.

Measures (positions in metres, tank origin south-west):

- ``R`` = R_n = sqrt(< <r^2>_n >_N): mean squared distance to the n nearest agents, averaged
  over agents, square root [m]. ``R_voronoi``: the same over each agent's Delaunay neighbours.
- ``hex`` = Hex_m = < |< exp(6 i delta) >_m| >_N: bond angles delta to the m nearest agents [1].
  ``hex_voronoi``: the same over the Delaunay neighbours. Note that Hex_m equals 1 on a perfect
  triangular lattice only when the m neighbours are the first shell (m = 6, or Delaunay): the
  second shell (sqrt(3) a, at 30 degrees) contributes -1 per bond, so the paper's m = 24 gives
  a small value even on a perfect lattice. It is a measure of change, hence the normalisation
  by the value near t = 0.
- ``tracer_ratio`` = Phi = phi_J / phi_tank, ``phi_agents`` = phi_J = <phi>_N (tracer
  interpolated bilinearly from the fluid cell centres around each agent, as the simulation
  reads it), ``phi_tank`` = mean of phi over the fluid cells (all cells have equal area) [1].
- Clusters: connected components of the graph whose links join agents closer than R_c
  (strictly); found on the Delaunay edges (exact: the minimum spanning tree lies in the
  triangulation) or from the shared nearest lists. The cluster-size distribution (CSD) rho_c(K) is per cluster: the fraction of
  clusters that have K agents. ``mean_cluster_size`` = <K> over clusters = N / N_clusters (the
  paper's first moment of rho_c); ``mean_cluster_size_per_agent`` = sum K^2 / sum K, the size of
  the cluster a randomly picked agent belongs to; ``cluster_size_p95``: the smallest K with at
  least 95 % of the clusters of size <= K (the inverted-CDF percentile of rho_c).
  R_c by default follows the tank (:func:`default_cluster_radius`); :func:`cluster_labels`
  gives one frame's agents their cluster labels, the one rule every picture colours by.
- ``density``: agents per cell divided by the cell area [1/m^2], on the tank grid.

Bad input: agents with a non-finite coordinate (lost tracks) are excluded and counted in
``n_missing``. With fewer valid agents than n or m, each agent uses all the others. With fewer
than two valid agents every neighbour measure is NaN (undefined), cluster measures are defined
from one agent on. Coincident agents give zero-length bonds: they count in R (r = 0) but carry no
direction, so they are left out of the Hex averages.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache

# pykdtree parallelises its queries with OpenMP over all cores unless told otherwise; a frame
# is one task (the sweep's workers and the triangulation thread already fill the cores), as
# with cKDTree's default workers=1. Set before OpenMP starts, i.e. before the import.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numba as nb
import numpy as np
from pykdtree.kdtree import KDTree
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError, cKDTree

N_NEAREST = 6  # n of R_n
M_NEAREST = 24  # m of Hex_m
HEXATIC_SYMMETRY = 6
#: The paper's R_c [m]: 0.5 m in its 30 m tank (grid 1), 1 m in its 90 m tank (grid 2).
GRID1_CLUSTER_RADIUS = 0.5
GRID2_CLUSTER_RADIUS = 1.0
LARGEST_GRID1_TANK = 60.0  # [m] tanks up to this edge take the grid-1 R_c, larger ones grid 2's
#: :func:`default_cluster_radius` in words, for help texts.
DEFAULT_CLUSTER_RADIUS_RULE = (f"{GRID1_CLUSTER_RADIUS:g} m for tanks up to "
                               f"{LARGEST_GRID1_TANK:g} m, {GRID2_CLUSTER_RADIUS:g} m above")

#: The per-frame series: name -> (unit, long name). Used for NetCDF output and plots.
SERIES: dict[str, tuple[str, str]] = {
    "R": ("m", "R_n: root of the mean squared distance to the n nearest agents"),
    "R_voronoi": ("m", "R with the Delaunay (Voronoi) neighbours"),
    "hex": ("1", "Hex_m: mean modulus of the 6-fold bond order over the m nearest agents"),
    "hex_voronoi": ("1", "Hex with the Delaunay (Voronoi) neighbours"),
    "tracer_ratio": ("1", "Phi = phi_J / phi_tank"),
    "phi_agents": ("1", "phi_J: mean tracer at the agents"),
    "phi_tank": ("1", "phi_tank: mean tracer over the fluid cells"),
    "mean_cluster_size": ("1", "mean cluster size <K>, each cluster weighted once"),
    "mean_cluster_size_per_agent": ("1", "mean size of an agent's cluster, sum K^2 / sum K"),
    "cluster_size_p95": ("1", "95th percentile of the cluster-size distribution (per cluster)"),
    "n_clusters": ("1", "number of clusters"),
    "n_agents": ("1", "number of agents with finite positions"),
    "n_missing": ("1", "number of agents with NaN positions (excluded)"),
}


@dataclass(frozen=True)
class TankGeometry:
    """Square tank of edge ``size`` [m] on a grid of ``solid.shape`` cells.

    Same conventions as ``jelly_sim_node.physics.grid.Grid`` (which can be passed wherever a tank is
    taken): cell (j, i) is row j from the south, column i from the west, its centre at
    ((i + 1/2) dx, (j + 1/2) dx); ``solid`` (ny, nx) is True in wall cells.
    """

    size: float
    solid: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        solid = np.asarray(self.solid, dtype=bool)
        if solid.ndim != 2 or solid.shape[0] != solid.shape[1]:
            raise ValueError(f"solid mask must be square (ny, nx), got shape {solid.shape}")
        if not self.size > 0:
            raise ValueError(f"tank size must be positive, got {self.size}")
        if solid.all():
            raise ValueError("solid mask has no fluid cell")
        object.__setattr__(self, "solid", solid)

    @classmethod
    def walled(cls, size: float, cells: int) -> TankGeometry:
        """A tank whose outer ring of cells is wall, as in the simulation."""
        solid = np.zeros((cells, cells), dtype=bool)
        solid[0, :] = solid[-1, :] = solid[:, 0] = solid[:, -1] = True
        return cls(float(size), solid)

    @property
    def cells(self) -> int:
        return self.solid.shape[1]

    @property
    def dx(self) -> float:
        """Cell edge [m]."""
        return self.size / self.cells

    @property
    def x_centres(self) -> np.ndarray:
        return (np.arange(self.cells) + 0.5) * self.dx

    @property
    def y_centres(self) -> np.ndarray:
        return (np.arange(self.cells) + 0.5) * self.dx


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
        self._point_of_valid = np.empty(self.n_agents, dtype=np.intp)
        self._point_of_valid[order] = np.arange(self.n_agents)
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
        where they are complete (the k-th neighbour at least ``radius`` away) and from a
        radius query around the denser points. ``"auto"`` takes the triangulation if it is
        already made or if more than 5 % of the points are dense (where radius queries
        would cost more), the nearest lists otherwise."""
        distance, index = self._nearest_distance, self._nearest_index
        complete = self.k_nearest == 0 or self.k_nearest >= self.n_agents - 1
        dense = (np.empty(0, dtype=np.intp) if complete
                 else np.flatnonzero(distance[:, -1] < radius))
        if method == "auto":
            method = ("delaunay" if self._triangulation is not None
                      or dense.size > 0.05 * self.n_agents else "nearest")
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
        if dense.size:
            lists = self._tree.query_ball_point(self.points[dense], radius, return_sorted=False)
            lengths = np.fromiter((len(x) for x in lists), dtype=np.intp, count=dense.size)
            j = self._point_of_valid[np.fromiter(
                (v for x in lists for v in x), dtype=np.intp, count=lengths.sum())]
            i = np.repeat(dense, lengths)
            bond = self.points[i] - self.points[j]
            keep = (np.einsum("ij,ij->i", bond, bond) < radius * radius) & (i != j)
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


# -- kernels on plain arrays (numba) ---------------------------------------------------------

@nb.njit(cache=True, inline="always")
def _add_bond(dx, dy, acc):
    """Add exp(6 i delta) of the bond (dx, dy) to acc = [re, im, count, sum r^2].

    (z / |z|)^6 = (z^2 / |z|^2)^3 in real arithmetic; a zero bond has no direction and only
    adds its r^2 (= 0)."""
    r2 = dx * dx + dy * dy
    acc[3] += r2
    if r2 > 0.0:
        c = (dx * dx - dy * dy) / r2  # cos 2 delta
        s = 2.0 * dx * dy / r2  # sin 2 delta
        acc[0] += c * (c * c - 3.0 * s * s)
        acc[1] += s * (3.0 * c * c - s * s)
        acc[2] += 1.0


@nb.njit(cache=True, fastmath=False)
def _bond_order_rows(x, y, index, psi_re, psi_im):
    """psi_6 over the neighbours ``index`` (P, k) of every point; NaN without a direction."""
    acc = np.zeros(4)
    for p in range(index.shape[0]):
        acc[:] = 0.0
        for c in range(index.shape[1]):
            q = index[p, c]
            _add_bond(x[q] - x[p], y[q] - y[p], acc)
        psi_re[p] = acc[0] / acc[2] if acc[2] > 0 else np.nan
        psi_im[p] = acc[1] / acc[2] if acc[2] > 0 else np.nan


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


@nb.njit(cache=True, fastmath=False)
def _bond_order_edges(x, y, edges, r2_mean, psi_re, psi_im):
    """psi_6 and the mean squared bond length of every point over undirected ``edges``.

    A bond and its reverse have the same exp(6 i delta) and r^2, so each edge adds the same
    to both ends."""
    p = x.size
    total = np.zeros((p, 4))
    degree = np.zeros(p)
    bond = np.zeros(4)
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        bond[:] = 0.0
        _add_bond(x[b] - x[a], y[b] - y[a], bond)
        for c in range(4):
            total[a, c] += bond[c]
            total[b, c] += bond[c]
        degree[a] += 1.0
        degree[b] += 1.0
    for q in range(p):
        r2_mean[q] = total[q, 3] / degree[q] if degree[q] > 0 else np.nan
        psi_re[q] = total[q, 0] / total[q, 2] if total[q, 2] > 0 else np.nan
        psi_im[q] = total[q, 1] / total[q, 2] if total[q, 2] > 0 else np.nan


@nb.njit(cache=True, fastmath=False)
def _tracer_at_points(x, y, tracer, solid, dx, out):
    """Tracer at each point, bilinear over the four surrounding cell centres (clamped to the
    grid) with solid corners dropped and the weights renormalised; NaN if no fluid weight.

    The same rule as the simulation's ``corner_weights`` / ``fluid_weights`` in
    ``jelly_sim_node.physics.grid``, restated here so the analysis reads observed data without the
    simulation core."""
    ny, nx = tracer.shape
    for p in range(x.size):
        fx = x[p] / dx - 0.5
        fy = y[p] / dx - 0.5
        i0 = min(max(int(np.floor(fx)), 0), nx - 2)
        j0 = min(max(int(np.floor(fy)), 0), ny - 2)
        wx = min(max(fx - i0, 0.0), 1.0)
        wy = min(max(fy - j0, 0.0), 1.0)
        total = 0.0
        value = 0.0
        for dj in range(2):
            for di in range(2):
                if not solid[j0 + dj, i0 + di]:
                    w = (wx if di else 1.0 - wx) * (wy if dj else 1.0 - wy)
                    total += w
                    value += w * tracer[j0 + dj, i0 + di]
        out[p] = value / total if total > 0.0 else np.nan


# -- measures on a FrameNeighbours -----------------------------------------------------------

def _voronoi_bonds(neighbours: FrameNeighbours) -> tuple[np.ndarray, np.ndarray]:
    """(<r^2> over Delaunay neighbours (P,) [m^2], psi_6 (P,) complex), cached per frame."""
    cached = neighbours._cache.get("voronoi")
    if cached is None:
        p = neighbours.n_agents
        r2, re, im = np.empty(p), np.empty(p), np.empty(p)
        _bond_order_edges(neighbours.x, neighbours.y, neighbours.delaunay_edges(), r2, re, im)
        cached = neighbours._cache["voronoi"] = (r2, re + 1j * im)
    return cached


def mean_square_distance(neighbours: FrameNeighbours,
                         n: int | str = N_NEAREST) -> tuple[float, np.ndarray]:
    """R_n = sqrt(< <r^2>_n >_N) [m] and the per-point <r^2>_n (P,) [m^2].

    ``n`` is a neighbour count (the n nearest) or ``"voronoi"`` (all Delaunay neighbours).
    NaN with fewer than two agents."""
    if n == "voronoi":
        r2_point = _voronoi_bonds(neighbours)[0]
    else:
        distance, _ = neighbours.nearest(int(n))
        if distance.shape[1] == 0:
            r2_point = np.full(neighbours.n_agents, np.nan)
        else:
            r2_point = np.einsum("ij,ij->i", distance, distance) / distance.shape[1]
    return _sqrt_nanmean(r2_point), r2_point


def hexatic_order(neighbours: FrameNeighbours,
                  m: int | str = M_NEAREST) -> tuple[float, np.ndarray]:
    """Hex_m = < |< exp(6 i delta) >_m| >_N [1] and the per-point complex psi_6 (P,).

    ``m`` is a neighbour count or ``"voronoi"``. delta is the angle of the bond to each
    neighbour against the x axis (east). NaN where an agent has no bond with a direction."""
    if m == "voronoi":
        psi = _voronoi_bonds(neighbours)[1]
    else:
        _, index = neighbours.nearest(int(m))
        p = neighbours.n_agents
        re, im = np.empty(p), np.empty(p)
        _bond_order_rows(neighbours.x, neighbours.y, index, re, im)
        psi = re + 1j * im
    return _nanmean(np.abs(psi)), psi


@dataclass(frozen=True)
class Clusters:
    """Connected components of the graph of links shorter than R_c.

    ``labels`` (P,) per point, cluster 0 the largest; ``sizes`` (C,) agents per cluster, in
    decreasing order; ``size_counts`` (K_max + 1,) number of clusters of each size K (index K).
    """

    labels: np.ndarray
    sizes: np.ndarray
    size_counts: np.ndarray

    def agent_labels(self, neighbours: FrameNeighbours) -> np.ndarray:
        """(N,) each agent's label in input row order, -1 for lost tracks."""
        return neighbours.to_agents(self.labels, fill=-1)

    @property
    def n_clusters(self) -> int:
        return int(self.sizes.size)

    @property
    def distribution(self) -> np.ndarray:
        """rho_c(K), (K_max + 1,): fraction of clusters of size K (per cluster)."""
        return self.size_counts / max(self.n_clusters, 1)

    @property
    def mean_size(self) -> float:
        """<K> per cluster: each cluster counted once (N / N_clusters)."""
        return float(self.sizes.sum() / self.n_clusters) if self.n_clusters else np.nan

    @property
    def mean_size_per_agent(self) -> float:
        """Mean size of the cluster of a randomly picked agent: sum K^2 / sum K."""
        total = self.sizes.sum()
        return float((self.sizes.astype(np.float64) ** 2).sum() / total) if total else np.nan

    @property
    def size_p95(self) -> float:
        """Smallest K such that at least 95 % of the clusters have size <= K."""
        if not self.n_clusters:
            return np.nan
        cumulative = np.cumsum(self.size_counts)
        return float(np.searchsorted(20 * cumulative, 19 * self.n_clusters, side="left"))


def find_clusters(neighbours: FrameNeighbours, cluster_radius: float,
                  method: str = "auto") -> Clusters:
    """Clusters: agents i, j are linked when |x_i - x_j| < R_c = ``cluster_radius`` [m].

    ``method`` chooses how the links are found (:meth:`FrameNeighbours.cluster_links`);
    every method gives the same clusters."""
    p = neighbours.n_agents
    if p == 0:
        empty = np.empty(0, dtype=np.intp)
        return Clusters(empty, empty, np.zeros(1, dtype=np.intp))
    i, j = neighbours.cluster_links(cluster_radius, method)
    # CSR built directly, in the dtypes csgraph works in, so it converts nothing.
    indptr = np.zeros(p + 1, dtype=np.int32)
    np.cumsum(np.bincount(i, minlength=p), out=indptr[1:])
    indices = j[np.argsort(i, kind="stable")].astype(np.int32)
    graph = csr_matrix((np.ones(i.size), indices, indptr), shape=(p, p))
    n_clusters, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels, minlength=n_clusters)
    rank = np.argsort(-sizes, kind="stable")
    relabel = np.empty(n_clusters, dtype=np.intp)
    relabel[rank] = np.arange(n_clusters)
    sizes = sizes[rank]
    return Clusters(relabel[labels], sizes, np.bincount(sizes))


def default_cluster_radius(tank_size: float) -> float:
    """R_c [m] when none is given, by the tank edge ``tank_size`` [m]: the paper's grid-1
    0.5 m for tanks up to 60 m, its grid-2 1 m for larger ones."""
    return GRID1_CLUSTER_RADIUS if tank_size <= LARGEST_GRID1_TANK else GRID2_CLUSTER_RADIUS


def cluster_labels(positions: np.ndarray, cluster_radius: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The clusters of one frame by agent, for pictures: (N,) labels in input row order
    (links shorter than ``cluster_radius`` [m], 0 the largest cluster, -1 a lost track: the
    ``FrameMetrics.cluster_labels`` of the same frame) and (C,) the cluster sizes, largest
    first.

    Args:
        positions: (N, 2) agent positions [m]; NaN rows are lost tracks.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    neighbours = FrameNeighbours(positions, k_nearest=1)
    clusters = find_clusters(neighbours, cluster_radius)
    return clusters.agent_labels(neighbours), clusters.sizes


def tracer_at(points: np.ndarray, tracer: np.ndarray, tank: TankGeometry) -> np.ndarray:
    """Tracer at points (P, 2) [m] from the cell-centre field ``tracer`` (ny, nx).

    Bilinear over the square of four cell centres around each point, solid corners dropped
    and the weights renormalised (walls hold no tracer): the rule the simulated agents sense
    the tracer by. NaN where all four corners are solid."""
    out = np.empty(points.shape[0])
    _tracer_at_points(np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1]),
                      np.ascontiguousarray(tracer, dtype=np.float64), tank.solid,
                      float(tank.dx), out)
    return out


def tracer_ratio(points: np.ndarray, tracer: np.ndarray,
                 tank: TankGeometry) -> tuple[float, float, float, np.ndarray]:
    """Phi = phi_J / phi_tank, phi_J = <phi>_N, phi_tank = <phi>_fluid cells, and the tracer
    at each point (P,). Phi is NaN while the tank holds no tracer (phi_tank = 0)."""
    tracer = np.asarray(tracer, dtype=np.float64)
    if tracer.shape != tank.solid.shape:
        raise ValueError(f"tracer shape {tracer.shape} != grid {tank.solid.shape}")
    at_points = tracer_at(points, tracer, tank)
    phi_agents = _nanmean(at_points)
    phi_tank = float(tracer[~tank.solid].mean())
    ratio = phi_agents / phi_tank if phi_tank > 0 else np.nan
    return ratio, phi_agents, phi_tank, at_points


def density_map(points: np.ndarray, tank: TankGeometry) -> np.ndarray:
    """Agents per cell over the cell area [1/m^2], (ny, nx); points outside the tank are
    not counted."""
    dx, nx = tank.dx, tank.cells
    i = np.floor(points[:, 0] / dx)
    j = np.floor(points[:, 1] / dx)
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < nx)
    cell = (j[inside] * nx + i[inside]).astype(np.intp)
    return np.bincount(cell, minlength=nx * nx).reshape(nx, nx) / (dx * dx)


def _nanmean(values: np.ndarray) -> float:
    """Mean over the finite entries, NaN if there is none."""
    total = values.sum()
    if np.isfinite(total):  # the usual case: no NaN, one pass
        return float(total / values.size) if values.size else np.nan
    finite = np.isfinite(values)
    return float(values[finite].mean()) if finite.any() else np.nan


def _sqrt_nanmean(values: np.ndarray) -> float:
    return float(np.sqrt(_nanmean(values)))


# -- everything for one frame -----------------------------------------------------------------

@dataclass(frozen=True)
class FrameMetrics:
    """All measures of one frame. Scalars as in :data:`SERIES`; per-agent arrays are (N,) in
    input row order with NaN (label -1) for lost tracks. NaN marks a measure that is undefined
    for this frame (no tracer given, fewer than two agents, ...)."""

    n_agents: int
    n_missing: int
    R: float  # [m]
    R_voronoi: float  # [m]
    hex: float
    hex_voronoi: float
    tracer_ratio: float
    phi_agents: float
    phi_tank: float
    n_clusters: int
    mean_cluster_size: float
    mean_cluster_size_per_agent: float
    cluster_size_p95: float
    mean_nearest_distance: float  # [m], the Clark-Evans distance
    cluster_size_counts: np.ndarray = field(repr=False)  # (K_max+1,) clusters of size K
    cluster_labels: np.ndarray = field(repr=False)  # (N,) int, -1 lost
    mean_square_distance: np.ndarray = field(repr=False)  # (N,) <r^2>_n [m^2]
    bond_order: np.ndarray = field(repr=False)  # (N,) complex psi_6 over m nearest
    mean_square_distance_voronoi: np.ndarray | None = field(repr=False, default=None)  # (N,)
    bond_order_voronoi: np.ndarray | None = field(repr=False, default=None)  # (N,) complex
    tracer_at_agents: np.ndarray | None = field(repr=False, default=None)  # (N,)
    density: np.ndarray | None = field(repr=False, default=None)  # (ny, nx) [1/m^2]

    def scalars(self) -> dict[str, float]:
        """The per-frame series of :data:`SERIES` as ``{name: value}``."""
        return {name: float(getattr(self, name)) for name in SERIES}


class SwarmStatistics:
    """The paper's swarm measures with fixed settings, computed frame by frame.

    Args:
        tank: the tank (``TankGeometry`` or the simulation's ``Grid``); needed for the tracer
            ratio and the density map, may be None for positions alone.
        n_nearest: n of R_n (default 6).
        m_nearest: m of Hex_m (default 24).
        cluster_radius: R_c [m], links shorter than this join clusters (default the
            paper's grid-1 0.5 m; :func:`default_cluster_radius` gives it by tank size).
        voronoi: also compute R and Hex over the Delaunay neighbours (one triangulation).
        overlap: triangulate on a helper thread during the nearest-neighbour query (see
            `FrameNeighbours`); False keeps every frame on the calling thread.

    Example::

        stats = SwarmStatistics(TankGeometry.walled(30.0, 41), cluster_radius=0.5)
        metrics = stats.compute(positions, tracer)
        metrics.R, metrics.hex, metrics.tracer_ratio, metrics.cluster_size_counts
    """

    def __init__(self, tank: TankGeometry | None = None, *, n_nearest: int = N_NEAREST,
                 m_nearest: int = M_NEAREST, cluster_radius: float = GRID1_CLUSTER_RADIUS,
                 voronoi: bool = True, overlap: bool = True) -> None:
        if n_nearest < 1 or m_nearest < 1:
            raise ValueError(f"n_nearest and m_nearest must be >= 1, got {n_nearest}, "
                             f"{m_nearest}")
        if not cluster_radius > 0:
            raise ValueError(f"cluster_radius must be positive, got {cluster_radius}")
        self.tank = tank
        self.n_nearest = int(n_nearest)
        self.m_nearest = int(m_nearest)
        self.cluster_radius = float(cluster_radius)
        self.voronoi = bool(voronoi)
        self.overlap = bool(overlap)

    def neighbours(self, positions: np.ndarray) -> FrameNeighbours:
        """The shared neighbour query for one frame."""
        return FrameNeighbours(positions, k_nearest=max(self.n_nearest, self.m_nearest),
                               triangulate=self.voronoi and self.overlap)

    def compute(self, positions: np.ndarray, tracer: np.ndarray | None = None) -> FrameMetrics:
        """All measures for one frame.

        Args:
            positions: (N, 2) agent positions [m]; NaN rows are lost tracks.
            tracer: (ny, nx) tracer at the cell centres [1], or None (tracer measures NaN).
        """
        nb = self.neighbours(positions)
        R, r2 = mean_square_distance(nb, self.n_nearest)
        hex_m, psi = hexatic_order(nb, self.m_nearest)
        R_vor = hex_vor = np.nan
        r2_vor = psi_vor = None
        if self.voronoi:
            R_vor, r2_vor = mean_square_distance(nb, "voronoi")
            hex_vor, psi_vor = hexatic_order(nb, "voronoi")
            r2_vor = nb.to_agents(r2_vor)
            psi_vor = nb.to_agents(psi_vor, np.nan + 0j)
        clusters = find_clusters(nb, self.cluster_radius)
        ratio = phi_agents = phi_tank = np.nan
        at_agents = density = None
        if tracer is not None:
            if self.tank is None:
                raise ValueError("a tracer field needs the tank geometry")
            ratio, phi_agents, phi_tank, at_points = tracer_ratio(nb.points, tracer, self.tank)
            at_agents = nb.to_agents(at_points)
        if self.tank is not None:
            density = density_map(nb.points, self.tank)
        return FrameMetrics(
            n_agents=nb.n_agents, n_missing=nb.n_missing,
            R=R, R_voronoi=R_vor, hex=hex_m, hex_voronoi=hex_vor,
            tracer_ratio=ratio, phi_agents=phi_agents, phi_tank=phi_tank,
            n_clusters=clusters.n_clusters, mean_cluster_size=clusters.mean_size,
            mean_cluster_size_per_agent=clusters.mean_size_per_agent,
            cluster_size_p95=clusters.size_p95,
            mean_nearest_distance=_nanmean(nb.nearest_distance),
            cluster_size_counts=clusters.size_counts,
            cluster_labels=clusters.agent_labels(nb),
            mean_square_distance=nb.to_agents(r2),
            bond_order=nb.to_agents(psi, np.nan + 0j),
            mean_square_distance_voronoi=r2_vor, bond_order_voronoi=psi_vor, tracer_at_agents=at_agents, density=density)
