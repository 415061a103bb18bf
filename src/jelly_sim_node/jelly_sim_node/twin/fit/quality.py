"""Fit quality: the observed tracks against twin runs of the fitted config and of the base
config (same N, tank, duration and frame rate), one distance per statistic of
`jelly_analysis_node.observables` side by side; the fit should reduce each distance it
targets.

The twin runs are seen as the tracker saw the animals: white position noise of the observed
tracks' level (`kinematics.segments.position_noise`, or given) is added to them, so that
the noise the chords do not remove counts alike on both sides."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from jelly_analysis_node.kinematics.segments import position_noise
from jelly_analysis_node.observables import (
    INDIVIDUAL,
    Observables,
    ObservablesResult,
    comparison_dataset,
    mean_distances,
)
from jelly_analysis_node.statistics import TankGeometry
from jelly_analysis_node.tracking.tracks import Tracks
from jelly_sim_node.params import Config
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

#: What the kinematic fit targets: the individual statistics, and the nearest-neighbour
#: distances through the repulsion radius R_i. The collective inference adds the rest.
KINEMATIC_TARGETS = (*INDIVIDUAL, "nearest_neighbour_distance")
CONFIGS = ("fitted", "base")


@dataclass(frozen=True)
class FitQuality:
    """The observables of the observed tracks and of each run of each config."""

    observed: ObservablesResult
    runs: dict[str, list[ObservablesResult]]  # {"fitted": [...], "base": [...]}
    targeted: tuple[str, ...]  # the statistics the fit targets
    seed: int
    tracker_noise: float  # [m], the white position noise added to the twin runs

    def to_dataset(self):
        """The curves and the distance table as an ``xarray.Dataset`` for the fit report
        (layout: `jelly_analysis_node.observables.comparison_dataset`)."""
        ds = comparison_dataset(self.observed, self.runs, self.targeted)
        ds.attrs.update({"title": "fit quality: the observed tracks against twin runs of the "
                                  "fitted and the base config", "seed": self.seed,
                         "tracker_noise_m": self.tracker_noise,
                         "runs_per_config": len(self.runs["fitted"])})
        return ds

    @property
    def distances(self) -> dict[str, dict[str, float]]:
        """{config: {statistic: distance, mean over the runs (NaN ones left out)}}."""
        return {config: mean_distances(self.observed, results)
                for config, results in self.runs.items()}

    @property
    def improved(self) -> dict[str, bool]:
        """For each targeted statistic: is the fitted config's distance below the base's?"""
        d = self.distances
        return {name: bool(d["fitted"][name] < d["base"][name]) for name in self.targeted}


def fit_quality(observed: Tracks, tank: TankGeometry, fitted: Config, base: Config, *,
                runs: int = 1, seed: int = 0, targeted: Iterable[str] = KINEMATIC_TARGETS,
                observables: Observables | None = None,
                tracker_noise: float | None = None) -> FitQuality:
    """Twin runs of ``fitted`` and ``base`` (already set to the observed tank and N) over the
    observed duration at its frame rate, ``runs`` each (seeds ``seed``, ``seed + 1``, ...,
    the same for both configs), and the observables of all of them.

    Args:
        observed: the tracks, in tank metres, with a frame rate.
        tank: the tank of the tracks and the configs.
        targeted: the statistics the fit targets (default `KINEMATIC_TARGETS`; add the
            collective ones when the collective parameters were inferred).
        observables: the settings of the statistics (default ``Observables(tank)``).
        tracker_noise: sigma of the white position noise added to the twin runs, per axis
            [m] (default: the observed tracks', `kinematics.segments.position_noise`).
    """
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    if not observed.fps or not observed.fps > 0:
        raise ValueError(f"{observed.source}: the fit quality needs the tracks' frame rate")
    if observed.n_frames < 2:
        raise ValueError(f"{observed.source}: the fit quality needs at least two frames")
    observables = observables or Observables(tank)
    targeted = tuple(targeted)
    uncomputed = sorted(set(targeted) - set(observables.names))
    if uncomputed:
        raise ValueError(f"targeted statistics {uncomputed} are not computed (observables: "
                         f"{list(observables.names)})")
    fps = float(observed.fps)
    duration = (observed.n_frames - 1) / fps
    noise = position_noise(observed) if tracker_noise is None else float(tracker_noise)
    if not noise >= 0:
        raise ValueError(f"tracker_noise must be >= 0 m, got {noise}")
    observed_result = observables.compute(observed).result
    results: dict[str, list[ObservablesResult]] = {}
    for name, cfg in zip(CONFIGS, (fitted, base), strict=True):
        cfg = cfg.updated({"run.dt": frame_step(fps, cfg.run.dt)})
        results[name] = []
        for r in range(runs):
            twin = simulate_tracks(cfg, fps, duration, seed=seed + r,
                                   source=f"twin run {r} of the {name} config")
            rng = np.random.default_rng([seed, r])
            twin.positions += rng.normal(0.0, noise, twin.positions.shape)
            results[name].append(observables.compute(twin).result)
    return FitQuality(observed_result, results, targeted, int(seed), noise)


def distance_table(quality: FitQuality) -> str:
    """The distances as text, a line per statistic: fitted, base, and whether targeted."""
    d = quality.distances
    width = max(len(n) for n in d["fitted"])
    lines = [f"{'statistic':<{width}}  {'fitted':>8}  {'base':>8}"]
    for name in d["fitted"]:
        mark = "  targeted" if name in quality.targeted else ""
        lines.append(f"{name:<{width}}  {d['fitted'][name]:8.3g}  {d['base'][name]:8.3g}"
                     f"{mark}")
    return "\n".join(lines)

