"""Clusters of one frame: connected components of the links shorter than R_c, their
size distribution, each agent's label, and the default R_c by tank size."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from jelly_analysis_node.statistics.neighbours import FrameNeighbours

#: The paper's R_c [m]: 0.5 m in its 30 m tank (grid 1), 1 m in its 90 m tank (grid 2).
GRID1_CLUSTER_RADIUS = 0.5
GRID2_CLUSTER_RADIUS = 1.0
LARGEST_GRID1_TANK = 60.0  # [m] tanks up to this edge take the grid-1 R_c, larger ones grid 2's
#: :func:`default_cluster_radius` in words, for help texts.
DEFAULT_CLUSTER_RADIUS_RULE = (f"{GRID1_CLUSTER_RADIUS:g} m for tanks up to "
                               f"{LARGEST_GRID1_TANK:g} m, {GRID2_CLUSTER_RADIUS:g} m above")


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
