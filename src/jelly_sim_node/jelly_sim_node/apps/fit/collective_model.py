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
from dataclasses import dataclass

import numpy as np

from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry, default_cluster_radius
from jelly_analysis_node.tracking.tracks import Tracks
from jelly_sim_node import params
from jelly_sim_node.apps.dask_cluster import set_worker_env

#: summary statistics of a recording: (tracks in tank metres, the tank) -> {name: value}
Summaries = Callable[[Tracks, TankGeometry], dict[str, float]]
#: equal time windows each statistic is averaged over (early, middle, late), so that the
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
    """The swarm's collective state over time, from positions alone.

    Per frame: R (the paper's R_6) and Hex (Hex_24), the mean nearest-neighbour distance,
    the mean size of an agent's cluster (sum K^2 / sum K, R_c by tank size), the swarm's
    radius of gyration (how far the density has spread) and the polarisation |<v / |v|>|
    (v: the displacement since the previous frame). Each is averaged over
    :data:`FRAMES_PER_WINDOW` frames spread evenly over each of :data:`SUMMARY_WINDOWS` equal
    windows after t = 0: ``{"R_0": ..., "R_1": ..., ...}``. Lost tracks (NaN) are left out
    per frame."""
    stats = SwarmStatistics(tank, cluster_radius=default_cluster_radius(tank.size),
                            voronoi=False, overlap=False)
    positions = tracks.positions
    time = tracks.time - tracks.time[0]
    if positions.shape[0] < 2 or not np.isfinite(time).all() or not time[-1] > 0:
        raise ValueError(f"{tracks.source}: the summaries need two or more frames with known "
                         f"times over a positive duration, got {positions.shape[0]} frame(s)")
    names = ("R", "hex", "nearest_distance", "cluster_size", "gyration_radius",
             "polarisation")
    window = np.minimum((time / time[-1] * SUMMARY_WINDOWS).astype(int), SUMMARY_WINDOWS - 1)
    out = {}
    for w in range(SUMMARY_WINDOWS):
        frames = np.flatnonzero((window == w) & (time > 0))
        frames = frames[np.unique(np.linspace(0, len(frames) - 1, FRAMES_PER_WINDOW).astype(int))
                        ] if len(frames) else frames
        values = np.array([_frame_summaries(stats, positions[k], positions[k - 1])
                           for k in frames]).reshape(len(frames), len(names))
        for name, column in zip(names, values.T, strict=True):
            out[f"{name}_{w}"] = float(np.nanmean(column)) if np.isfinite(column).any() \
                else math.nan
    return out


def _frame_summaries(stats: SwarmStatistics, frame: np.ndarray,
                     previous: np.ndarray) -> tuple[float, ...]:
    """One frame's R, Hex, nearest distance, cluster size, gyration radius, polarisation."""
    metrics = stats.compute(frame)
    finite = np.isfinite(frame).all(axis=1)
    spread = frame[finite] - frame[finite].mean(axis=0) if finite.any() else frame[:0]
    step = frame - previous
    length = np.hypot(step[:, 0], step[:, 1])
    moving = np.isfinite(length) & (length > 0)
    heading = step[moving] / length[moving, None]
    return (metrics.R, metrics.hex, metrics.mean_nearest_distance,
            metrics.mean_cluster_size_per_agent,
            math.sqrt(np.mean(np.sum(spread**2, axis=1))) if len(spread) else math.nan,
            float(np.hypot(*heading.mean(axis=0))) if len(heading) else math.nan)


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
        from jelly_sim_node.apps.fit.twin_runs import simulate_tracks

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
