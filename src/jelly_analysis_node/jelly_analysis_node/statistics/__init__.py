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
  A CSD's maximum-likelihood log-normal (per cluster or per agent), its 95 % readings and
  the bootstrap over runs: :mod:`.size_distribution`.
- ``density``: agents per cell divided by the cell area [1/m^2], on the tank grid.

Bad input: agents with a non-finite coordinate (lost tracks) are excluded and counted in
``n_missing``. With fewer valid agents than n or m, each agent uses all the others. With fewer
than two valid agents every neighbour measure is NaN (undefined), cluster measures are defined
from one agent on. Coincident agents give zero-length bonds: they count in R (r = 0) but carry no
direction, so they are left out of the Hex averages.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jelly_analysis_node.statistics.clusters import (
    DEFAULT_CLUSTER_RADIUS_RULE,
    GRID1_CLUSTER_RADIUS,
    GRID2_CLUSTER_RADIUS,
    LARGEST_GRID1_TANK,
    Clusters,
    cluster_labels,
    default_cluster_radius,
    find_clusters,
)
from jelly_analysis_node.statistics.measures import (
    HEXATIC_SYMMETRY,
    density_map,
    finite_mean,
    hexatic_order,
    mean_square_distance,
    tracer_at,
    tracer_ratio,
)
from jelly_analysis_node.statistics.neighbours import M_NEAREST, N_NEAREST, FrameNeighbours
from jelly_analysis_node.statistics.tank import TankGeometry

__all__ = ["DEFAULT_CLUSTER_RADIUS_RULE", "GRID1_CLUSTER_RADIUS", "GRID2_CLUSTER_RADIUS",
           "HEXATIC_SYMMETRY", "LARGEST_GRID1_TANK", "M_NEAREST", "N_NEAREST", "SERIES",
           "Clusters", "FrameMetrics", "FrameNeighbours", "SwarmStatistics", "TankGeometry",
           "cluster_labels", "default_cluster_radius", "density_map", "find_clusters",
           "hexatic_order", "mean_square_distance", "tracer_at", "tracer_ratio"]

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
        voronoi_max_agents: frames of more agents skip the Voronoi variants (NaN); None =
            no limit.

    Example::

        stats = SwarmStatistics(TankGeometry.walled(30.0, 41), cluster_radius=0.5)
        metrics = stats.compute(positions, tracer)
        metrics.R, metrics.hex, metrics.tracer_ratio, metrics.cluster_size_counts
    """

    def __init__(self, tank: TankGeometry | None = None, *, n_nearest: int = N_NEAREST,
                 m_nearest: int = M_NEAREST, cluster_radius: float = GRID1_CLUSTER_RADIUS,
                 voronoi: bool = True, overlap: bool = True,
                 voronoi_max_agents: int | None = None) -> None:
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
        self.voronoi_max_agents = voronoi_max_agents

    def voronoi_for(self, n_agents: int) -> bool:
        """Whether a frame of ``n_agents`` gets the Voronoi variants: asked for, and not
        beyond ``voronoi_max_agents`` (the triangulation costs several times the rest)."""
        return self.voronoi and (self.voronoi_max_agents is None
                                 or n_agents <= self.voronoi_max_agents)

    def neighbours(self, positions: np.ndarray) -> FrameNeighbours:
        """The shared neighbour query for one frame."""
        return FrameNeighbours(positions, k_nearest=max(self.n_nearest, self.m_nearest),
                               triangulate=self.voronoi_for(len(positions)) and self.overlap)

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
        if self.voronoi_for(len(positions)):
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
            mean_nearest_distance=finite_mean(nb.nearest_distance),
            cluster_size_counts=clusters.size_counts,
            cluster_labels=clusters.agent_labels(nb),
            mean_square_distance=nb.to_agents(r2),
            bond_order=nb.to_agents(psi, np.nan + 0j),
            mean_square_distance_voronoi=r2_vor, bond_order_voronoi=psi_vor, tracer_at_agents=at_agents, density=density)
