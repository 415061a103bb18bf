"""Simulation against observation: differences of the swarm measures and distances between
distributions (ROS-free; the analysis node publishes them on ``/jelly/comparison``).

Per frame, from the latest :class:`~.statistics.FrameMetrics` of each stream:

- ``R_difference`` [m], ``hex_difference`` [1], ``mean_cluster_size_difference`` [1]:
  sim minus observed (the paper's R_n, Hex_m and <K> per cluster).

Over a sliding window of stamps (default 60 s) per stream, so that single frames of a few
dozen animals do not dominate:

- ``csd_distance`` [1]: Kolmogorov-Smirnov distance max_K |F_sim(K) - F_obs(K)| between the
  window-averaged cluster-size distributions rho_c(K) (per cluster, as
  ``timeseries.windowed_distribution``); 0 = identical, 1 = disjoint.
- ``csd_wasserstein`` [agents]: earth mover's distance sum_K |F_sim(K) - F_obs(K)| between the
  same distributions (how many agents the typical cluster size differs by).
- ``density_distance`` [1]: Hellinger distance sqrt(1 - sum_x sqrt(p(x) q(x))) between the
  window-averaged density maps, each normalised to a probability over the cells; 0 = same
  occupancy pattern, 1 = no overlap. Needs both streams on the same grid.
- ``time_offset`` [s]: stamp of the sim frame minus stamp of the observed frame compared.
- ``window_frames_sim``, ``window_frames_observed``: frames in each window.

Undefined values are NaN (no clusters yet, empty density maps, different grids).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from jelly_analysis_node import timeseries as ts
from jelly_analysis_node.statistics import FrameMetrics

DEFAULT_WINDOW = 60.0  # [s]

#: name -> (unit, long name)
COMPARISON_SERIES: dict[str, tuple[str, str]] = {
    "R_difference": ("m", "R_n sim - R_n observed"),
    "hex_difference": ("1", "Hex_m sim - Hex_m observed"),
    "mean_cluster_size_difference": ("1", "<K> sim - <K> observed (per cluster)"),
    "csd_distance": ("1", "Kolmogorov-Smirnov distance between window-averaged CSDs"),
    "csd_wasserstein": ("1", "earth mover's distance between window-averaged CSDs [agents]"),
    "density_distance": ("1", "Hellinger distance between window-averaged density maps"),
    "time_offset": ("s", "stamp of the sim frame - stamp of the observed frame"),
    "window_frames_sim": ("1", "sim frames in the comparison window"),
    "window_frames_observed": ("1", "observed frames in the comparison window"),
}


@dataclass(frozen=True)
class _Sample:
    time: float
    size_counts: np.ndarray
    density: np.ndarray | None


class MetricsWindow:
    """The frames of one stream within the last ``window`` seconds of stamps: their
    cluster-size counts and density maps, and the latest frame's metrics. A stamp more than
    ``window`` older than the newest one (a replay that loops, a restarted clock) starts the
    window afresh."""

    def __init__(self, window: float = DEFAULT_WINDOW) -> None:
        if not window > 0:
            raise ValueError(f"window must be positive, got {window}")
        self.window = float(window)
        self._samples: deque[_Sample] = deque()
        self._newest = -math.inf
        self.latest: FrameMetrics | None = None
        self.latest_time = math.nan

    def __len__(self) -> int:
        return len(self._samples)

    def add(self, time: float, metrics: FrameMetrics) -> None:
        time = float(time)
        if time < self._newest - self.window:
            self._samples.clear()
            self._newest = -math.inf
        self._samples.append(_Sample(time, np.asarray(metrics.cluster_size_counts),
                                     metrics.density))
        self._newest = max(self._newest, time)
        self.latest, self.latest_time = metrics, time
        while self._samples and self._samples[0].time < self._newest - self.window:
            self._samples.popleft()

    def distribution(self) -> np.ndarray:
        """rho_c(K) averaged over the window (index K), NaN-filled if no frame has clusters."""
        if not self._samples:
            return np.full(1, np.nan)
        k = max(s.size_counts.size for s in self._samples)
        counts = np.zeros((len(self._samples), k))
        for row, s in enumerate(self._samples):
            counts[row, :s.size_counts.size] = s.size_counts
        times = np.array([s.time for s in self._samples])
        return ts.windowed_distribution(counts, times, window=None)

    def density(self) -> np.ndarray | None:
        """Time-averaged density map [1/m^2] over the window (None without maps)."""
        maps = [s.density for s in self._samples if s.density is not None]
        if not maps or any(m.shape != maps[0].shape for m in maps):
            return None
        return np.mean(np.stack(maps), axis=0)


def ks_distance(rho_a: np.ndarray, rho_b: np.ndarray) -> float:
    """max_K |F_a(K) - F_b(K)| of two distributions over K (index), any lengths."""
    fa, fb = _cdfs(rho_a, rho_b)
    return float(np.max(np.abs(fa - fb))) if fa is not None else math.nan


def wasserstein_distance(rho_a: np.ndarray, rho_b: np.ndarray) -> float:
    """Earth mover's distance sum_K |F_a(K) - F_b(K)| (unit steps of K)."""
    fa, fb = _cdfs(rho_a, rho_b)
    return float(np.sum(np.abs(fa - fb))) if fa is not None else math.nan


def _cdfs(rho_a: np.ndarray, rho_b: np.ndarray):
    a, b = np.asarray(rho_a, dtype=np.float64), np.asarray(rho_b, dtype=np.float64)
    if not (np.isfinite(a).all() and np.isfinite(b).all()) or a.sum() <= 0 or b.sum() <= 0:
        return None, None
    k = max(a.size, b.size)
    a = np.pad(a, (0, k - a.size)) / a.sum()
    b = np.pad(b, (0, k - b.size)) / b.sum()
    return np.cumsum(a), np.cumsum(b)


def hellinger_distance(map_a: np.ndarray | None, map_b: np.ndarray | None) -> float:
    """Hellinger distance between two non-negative maps normalised to unit sum; NaN if a map
    is missing, empty or the shapes differ."""
    if map_a is None or map_b is None or np.shape(map_a) != np.shape(map_b):
        return math.nan
    a, b = np.asarray(map_a, dtype=np.float64), np.asarray(map_b, dtype=np.float64)
    sa, sb = a.sum(), b.sum()
    if not (sa > 0 and sb > 0):
        return math.nan
    bc = float(np.sum(np.sqrt((a / sa) * (b / sb))))
    return math.sqrt(max(0.0, 1.0 - bc))


def compare(sim: MetricsWindow, observed: MetricsWindow) -> dict[str, float]:
    """The :data:`COMPARISON_SERIES` from the latest frame and the window of each stream.
    Raises ValueError if a stream has no frame yet."""
    a, b = sim.latest, observed.latest
    if a is None or b is None:
        raise ValueError("both streams need a frame before they can be compared")
    rho_a, rho_b = sim.distribution(), observed.distribution()
    return {
        "R_difference": a.R - b.R,
        "hex_difference": a.hex - b.hex,
        "mean_cluster_size_difference": a.mean_cluster_size - b.mean_cluster_size,
        "csd_distance": ks_distance(rho_a, rho_b),
        "csd_wasserstein": wasserstein_distance(rho_a, rho_b),
        "density_distance": hellinger_distance(sim.density(), observed.density()),
        "time_offset": sim.latest_time - observed.latest_time,
        "window_frames_sim": float(len(sim)),
        "window_frames_observed": float(len(observed)),
    }
