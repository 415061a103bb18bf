"""Ensemble forecasts of the swarm from an observed frame: the twin run ahead.

From the frame observed at t0 (positions, and headings and turning rates from the tracks'
recent motion: `assimilation`), M members of the calibrated twin run ``horizon`` seconds
ahead, each from `assimilation.state_from_observed` with its own random draws of what the
frame does not say (member k: seed + k, for its start and its heading noise). The same seeds
run the uncalibrated twin (the base config's model coefficients in the same tank,
`uncalibrated_config`), and persistence (the t0 frame itself) is the reference forecast
that knows no dynamics. `scores.score_forecast` scores all three against the frame the tank
shows at t0 + horizon.

The forecast metrics of a frame (`forecast_metrics`, one function for members and observed
frames alike): R = R_6 (root mean squared distance to the 6 nearest), Hex_24, the mean
nearest-neighbour distance, the mean cluster size <K> (links shorter than R_c, fixed per
forecast: given, or the fit's rule `pipeline.cluster_radius_of` on the t0 frame) and the
density map on the tank grid (agents per m^2 of each fluid cell; NaN in wall cells, agents
in wall cells not counted).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry
from jelly_sim_node.params import Config
from jelly_sim_node.physics import model
from jelly_sim_node.physics.grid import Grid
from jelly_sim_node.simulation import LIVE_SECTIONS, Simulation
from jelly_sim_node.twin.assimilation import state_from_observed
from jelly_sim_node.twin.fit.pipeline import cluster_radius_of

#: The scalar forecast metrics, in the order published.
METRICS = ("R", "hex", "mean_nearest_distance", "mean_cluster_size")


class ForecastMetrics(NamedTuple):
    """The forecast metrics of one frame: ``values`` by name (`METRICS`) and the density
    map (ny, nx) [1/m^2], NaN in wall cells."""

    values: dict[str, float]
    density: np.ndarray


def forecast_metrics(positions: np.ndarray, tank: TankGeometry,
                     cluster_radius: float) -> ForecastMetrics:
    """The forecast metrics of a frame of positions (n, 2) [m] (NaN rows: lost tracks)."""
    m = SwarmStatistics(tank, cluster_radius=cluster_radius, voronoi=False,
                        overlap=False).compute(np.asarray(positions, dtype=np.float64))
    values = {"R": m.R, "hex": m.hex, "mean_nearest_distance": m.mean_nearest_distance,
              "mean_cluster_size": m.mean_cluster_size}
    return ForecastMetrics({k: float(v) for k, v in values.items()},
                           np.where(tank.solid, np.nan, m.density))


@dataclass(frozen=True)
class Ensemble:
    """The members of one config: ``values`` metric -> (M,), ``density`` (M, ny, nx), the
    seeds they ran with."""

    seeds: tuple[int, ...]
    values: dict[str, np.ndarray]
    density: np.ndarray

    @classmethod
    def of(cls, seeds: tuple[int, ...], members: list[ForecastMetrics]) -> Ensemble:
        return cls(seeds, {k: np.array([m.values[k] for m in members]) for k in METRICS},
                   np.array([m.density for m in members]))

    @property
    def members(self) -> int:
        return len(self.seeds)

    def mean(self, metric: str) -> float:
        return float(np.mean(self.values[metric]))

    def spread(self, metric: str) -> float:
        """The members' sample standard deviation (NaN for one member)."""
        x = self.values[metric]
        return float(np.std(x, ddof=1)) if x.size > 1 else math.nan

    def range(self, metric: str) -> tuple[float, float]:
        x = self.values[metric]
        return float(np.min(x)), float(np.max(x))

    @property
    def mean_density(self) -> np.ndarray:
        return self.density.mean(axis=0)


@dataclass(frozen=True)
class Forecast:
    """An ensemble forecast issued at ``t0`` [s of tank time] for ``t0 + horizon``: the
    calibrated and the uncalibrated ensembles, persistence (the t0 frame's metrics), the
    tank and R_c the metrics were computed with, a note on the start state, and the wall
    and CPU time it took [s] (their ratio shows how much of a core it had)."""

    t0: float
    horizon: float
    cluster_radius: float
    tank: TankGeometry
    persistence: ForecastMetrics
    calibrated: Ensemble
    uncalibrated: Ensemble
    n_agents: int
    note: str
    wall_seconds: float
    cpu_seconds: float

    @property
    def valid_at(self) -> float:
        return self.t0 + self.horizon

    def metrics_of(self, positions: np.ndarray) -> ForecastMetrics:
        """The forecast metrics of an observed frame, with this forecast's tank and R_c."""
        return forecast_metrics(positions, self.tank, self.cluster_radius)

    def published(self) -> dict[str, float]:
        """The calibrated ensemble as published: ``<metric>`` (mean), ``<metric>_spread``
        (sd), ``<metric>_lo`` / ``_hi`` (the members' range) for each of `METRICS`, then
        t0, horizon, members and cluster_radius."""
        out: dict[str, float] = {}
        for k in METRICS:
            lo, hi = self.calibrated.range(k)
            out |= {k: self.calibrated.mean(k), f"{k}_spread": self.calibrated.spread(k),
                    f"{k}_lo": lo, f"{k}_hi": hi}
        return out | {"t0": self.t0, "horizon": self.horizon,
                      "members": float(self.calibrated.members),
                      "cluster_radius": self.cluster_radius}


def uncalibrated_config(calibrated: Config, base: Config) -> Config:
    """The uncalibrated twin: ``base``'s model coefficients (the sections of
    `simulation.LIVE_SECTIONS`) in ``calibrated``'s tank, agents, run and flow."""
    return calibrated.updated({k: v for k, v in base.flat().items()
                               if k.split(".")[0] in LIVE_SECTIONS})


def ensemble_forecast(cfg: Config, baseline_cfg: Config, positions: np.ndarray,
                      theta: np.ndarray, turning_rate: np.ndarray, *, horizon: float,
                      members: int, seed: int, cluster_radius: float = 0.0,
                      t0: float = 0.0, uncalibrated_members: int | None = None) -> Forecast:
    """Forecast the frame ``positions`` (n, 2) [m, the twin's tank], with headings
    ``theta`` [rad] and turning rates [rad/s] (NaN: unknown, drawn), ``horizon`` s ahead:
    ``members`` runs of ``cfg`` (seeds seed .. seed + members - 1) and
    ``uncalibrated_members`` (default ``members``) of ``baseline_cfg`` (the first of those
    seeds), run one after the other in this process. ``cluster_radius`` 0: the fit's rule on
    this frame.

    Raises ValueError naming the problem (no finite position, a bad horizon or member count,
    configs of different tanks)."""
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive number of seconds, got {horizon!r}")
    uncalibrated_members = members if uncalibrated_members is None else uncalibrated_members
    for name, count in (("members", members), ("uncalibrated_members", uncalibrated_members)):
        if int(count) != count or count < 1:
            raise ValueError(f"{name} must be a whole number >= 1, got {count!r}")
    if not (math.isfinite(cluster_radius) and cluster_radius >= 0):
        raise ValueError(f"cluster_radius must be >= 0 (0: the fit's rule), got "
                         f"{cluster_radius!r}")
    start, cpu = time.perf_counter(), time.process_time()
    positions = np.asarray(positions, dtype=np.float64)
    n = int(np.isfinite(positions).all(axis=1).sum())
    if n == 0:
        raise ValueError("the observed frame has no agent with a finite position")
    cfg, baseline_cfg = (c.updated({"agents.n": n}) for c in (cfg, baseline_cfg))
    if (cfg.tank, cfg.run.dt) != (baseline_cfg.tank, baseline_cfg.run.dt):
        raise ValueError("the calibrated and the uncalibrated config must share the tank and "
                         "run.dt (see uncalibrated_config)")
    grid = Grid.from_config(cfg)
    tank = TankGeometry(grid.size, grid.solid)
    radius = cluster_radius or cluster_radius_of([positions], tank.size)
    note = ""
    ensembles = []
    for config, count in ((cfg, members), (baseline_cfg, uncalibrated_members)):
        seeds = tuple(range(int(seed), int(seed) + int(count)))
        results = []
        for s in seeds:
            sim = Simulation(config, seed=s)
            state, member_note = state_from_observed(positions, theta, turning_rate, sim.grid,
                                                     config, np.random.default_rng(s))
            note = note or member_note
            sim.reset(state)
            sim.run_until(horizon)
            results.append(forecast_metrics(sim.state[[model.X, model.Y]].T, tank, radius))
        ensembles.append(Ensemble.of(seeds, results))
    return Forecast(t0=float(t0), horizon=float(horizon), cluster_radius=radius, tank=tank,
                    persistence=forecast_metrics(positions, tank, radius),
                    calibrated=ensembles[0], uncalibrated=ensembles[1], n_agents=n,
                    note=note, wall_seconds=time.perf_counter() - start,
                    cpu_seconds=time.process_time() - cpu)
