"""The collective fit's forward model, as it runs on a dask worker: a config with the sampled
parameters simulated in-process (`twin_runs.simulate_tracks`) and reduced to the summary
statistics the fit compares (`swarm_summaries`, or any function of the same form).

Nothing here starts a process or writes a file: a worker builds one `Simulation` per call
(cheap next to the run) on kernels compiled and cached once (numba ``cache=True``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from jelly_analysis_node.observables import COLLECTIVE, Observables
from jelly_analysis_node.statistics import TankGeometry
from jelly_analysis_node.tracking.tracks import Tracks
from jelly_sim_node import params
from jelly_sim_node.dask_cluster import set_worker_env

#: summary statistics of a recording: (tracks in tank metres, the tank) -> {name: value}
Summaries = Callable[[Tracks, TankGeometry], dict[str, float]]
#: equal time windows each statistic is reduced over (early, middle, late), so that the
#: summaries see how the swarm evolves, not only where it ends
SUMMARY_WINDOWS = 3
#: frames measured per window: a swarm changes little from one frame to the next, so more
#: frames add cost, not information
FRAMES_PER_WINDOW = 10


def tank_of(cfg: params.Config) -> TankGeometry:
    """The tank of ``cfg`` as the statistics take it."""
    from jelly_sim_node.physics.grid import Grid

    grid = Grid.from_config(cfg)
    return TankGeometry(grid.size, grid.solid)


def swarm_summaries(tracks: Tracks, tank: TankGeometry) -> dict[str, float]:
    """The swarm's collective state over time, from positions alone: the collective
    observables (`jelly_analysis_node.observables`) of each of :data:`SUMMARY_WINDOWS` equal
    time windows, :data:`FRAMES_PER_WINDOW` frames each, reduced to one number apiece:

    - ``nearest_neighbour_distance_w``, ``cluster_size_w``: the means of the nearest-neighbour
      distance [m] and of the cluster-size distribution (per cluster, the paper's <K>);
    - ``R_w``, ``hex_w``, ``polarisation_w``: the means of those series;
    - ``density_area_w``: the area the window's mean density map covers [m^2], its
      participation (sum rho)^2 / sum rho^2 times the cell area (on the tank's grid).
    """
    times = tracks.time - tracks.time[0]
    if tracks.n_frames < 2 or not np.isfinite(times).all() or not times[-1] > 0:
        raise ValueError(f"{tracks.source}: the summaries need two or more frames with known "
                         f"times over a positive duration, got {tracks.n_frames} frame(s)")
    span = times[-1] / SUMMARY_WINDOWS
    observables = Observables(tank, names=COLLECTIVE, frame_interval=span / FRAMES_PER_WINDOW,
                              density_cells=None)
    window = np.minimum((times / span).astype(int), SUMMARY_WINDOWS - 1)
    out = {}
    for w in range(SUMMARY_WINDOWS):
        part = np.flatnonzero(window == w)
        curves = observables.compute(replace(
            tracks, frames=tracks.frames[part], time=tracks.time[part],
            positions=tracks.positions[part])).result.curves
        density = curves["density"].y
        out |= {f"nearest_neighbour_distance_{w}": _mean(curves["nearest_neighbour_distance"]),
                f"cluster_size_{w}": _mean(curves["csd"]), f"R_{w}": _mean(curves["R"]),
                f"hex_{w}": _mean(curves["hex"]),
                f"polarisation_{w}": _mean(curves["polarisation"]),
                f"density_area_{w}": float(density.sum() ** 2 / np.sum(density**2) * tank.dx**2)
                if density.any() else math.nan}
    return out


def _mean(curve) -> float:
    """The mean of a series, or of a distribution (the mean of its quantile curve)."""
    y = curve.y[np.isfinite(curve.y)]
    return float(y.mean()) if y.size else math.nan


@dataclass(frozen=True)
class CollectiveModel:
    """One forward simulation of the fit, called by pyabc with the sampled parameters.

    ``base`` is the base config as JSON (it pickles small and exactly); each call applies the
    parameters (dotted keys), draws the simulation's seed from numpy's global generator (which
    the sampler seeds per evaluation), simulates ``duration`` s recorded at ``fps`` and
    returns ``summaries(tracks, tank)``."""

    base: str
    fps: float
    duration: float
    summaries: Summaries = swarm_summaries

    def __call__(self, parameters: Mapping[str, float]) -> dict[str, float]:
        set_worker_env()  # before the simulation loads numba
        from jelly_sim_node.twin.fit.twin_runs import simulate_tracks

        cfg = _config(self.base).updated({k: float(v) for k, v in parameters.items()})
        seed = int(np.random.randint(0, 2**62))
        tracks = simulate_tracks(cfg, self.fps, self.duration, seed=seed, source="ABC model")
        return self.summaries(tracks, tank_of(cfg))


_configs: dict[str, params.Config] = {}


def _config(text: str) -> params.Config:
    """The base config, validated once per worker process."""
    if text not in _configs:
        _configs.clear()
        _configs[text] = params.from_dict(json.loads(text))
    return _configs[text]
