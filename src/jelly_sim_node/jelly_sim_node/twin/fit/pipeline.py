"""`fit_tracks`: the twin of a tank from its tracks, as a library call (``jelly-sim fit`` is
its command line). Tracks in, a `TankFit` out: every estimate with its interval, the
fitted config (complete, valid for ``jelly-sim run`` and the sim node), the collective
posterior and the fit quality when asked for."""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np
from scipy.spatial import cKDTree

from jelly_analysis_node.observables import COLLECTIVE, Observables
from jelly_analysis_node.statistics.clusters import default_cluster_radius
from jelly_analysis_node.tracking.tracks import Tracks
from jelly_sim_node import __version__
from jelly_sim_node.params import Config, ConfigError, parameter_table
from jelly_sim_node.twin.fit.estimates import (
    ParameterEstimate,
    config_updates,
    estimate,
)
from jelly_sim_node.twin.fit.kinematics_fit import KinematicsFit, fit_kinematics
from jelly_sim_node.twin.fit.tank import FitError, TwinTank, animals_per_frame, twin_tank
from jelly_sim_node.twin.fit.twin_runs import frame_step

#: A posterior interval wider than this share of its prior's range identifies nothing.
MAX_POSTERIOR_SHARE = 0.5
#: Shortest recording a fit accepts [s] and fewest frames.
MIN_SECONDS = 5.0
MIN_FRAMES = 50


@dataclass
class TankFit:
    """What `fit_tracks` found; ``config`` is the twin's, ``base`` the config it started from
    (``base_in_tank``: the base's parameters in the observed tank, the comparison's)."""

    source: str
    tracks_format: str
    tank: TwinTank
    kinematics: KinematicsFit
    rows: list[ParameterEstimate]
    config: Config
    base: Config
    base_in_tank: Config
    collective: object | None = None  # collective.CollectiveFit
    quality: object | None = None  # quality.FitQuality
    created: str = ""
    wall_time: float = 0.0
    notes: list[str] = field(default_factory=list)
    code_version: str = __version__

    def row(self, symbol: str) -> ParameterEstimate:
        return next(r for r in self.rows if r.symbol == symbol)


def check_tracks(tracks: Tracks) -> None:
    """FitError, naming the problem, for tracks a fit cannot use."""
    name = tracks.source
    if tracks.fps is None or not (math.isfinite(tracks.fps) and tracks.fps > 0):
        raise FitError(f"{name}: the file has no frame rate; give it with --fps")
    if tracks.units != "m":
        raise FitError(f"{name}: positions are in {tracks.units!r}, not metres; give "
                       "--calibration CAL.yaml or --tank-size M")
    seen = animals_per_frame(tracks)
    if not seen.any():
        raise FitError(f"{name}: every position is missing (NaN) in {tracks.n_frames} frames "
                       f"x {tracks.n_ids} ids")
    span = tracks.n_frames / tracks.fps
    if tracks.n_frames < MIN_FRAMES or span < MIN_SECONDS:
        raise FitError(f"{name}: too few frames ({tracks.n_frames}, {span:.3g} s at "
                       f"{tracks.fps:g} fps); a fit needs at least {MIN_FRAMES} frames and "
                       f"{MIN_SECONDS:g} s")
    animals = int((np.isfinite(tracks.positions[..., 0]).any(axis=0)).sum())
    if animals < 2:
        raise FitError(f"{name}: only {animals} animal is tracked; a fit needs at least 2 "
                       "(intervals resample animals, the repulsion needs pairs)")


def fit_tracks(tracks: Tracks, inner_size: float, base: Config, *,
               collective: dict[str, tuple[float, float]] | None = None,
               collective_options: dict | None = None, quality: bool = True,
               quality_runs: int = 1, n_bootstrap: int = 20, seed: int = 0,
               log: Callable[[str], None] = print) -> TankFit:
    """Fit the twin of the tank ``tracks`` (tank metres, walls at 0 and ``inner_size`` [m],
    a frame rate) were recorded in, starting from ``base``.

    ``collective``: the keys to infer by ABC-SMC with their prior ranges (None: none);
    ``collective_options`` go to `collective.infer_collective` (scheduler, workers,
    population_size, generations, ...).
    ``quality``: compare twin runs of the fitted and the base config with the tracks."""
    t0 = wallclock.perf_counter()
    check_tracks(tracks)
    kinematics = fit_kinematics(tracks, inner_size, base, seed=seed, n_bootstrap=n_bootstrap,
                                log=log)
    walls = kinematics.walls
    tank = twin_tank(tracks, inner_size, walls.onset_distance if walls.identified else None,
                     base.tank.size / base.tank.cells)
    dt = frame_step(tank.fps, base.run.dt)
    run = {"run.dt": dt, "output.interval": max(1, round(base.output.interval / dt)) * dt,
           "run.seed": seed}
    rows = kinematics.rows + _tank_rows(tank)
    try:
        base_in_tank = base.updated({**tank.config_updates(), **run})
        fitted = base.updated({**tank.config_updates(), **run, **config_updates(rows)})
    except ConfigError as err:
        raise FitError(f"the fitted values make no valid config: {err}") from None
    fit = TankFit(source=tracks.source, tracks_format=tracks.format, tank=tank,
                  kinematics=kinematics, rows=rows, config=fitted, base=base,
                  base_in_tank=base_in_tank,
                  created=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
                  notes=[*tracks.qa.notes, *kinematics.notes])
    twin_tracks = tank.to_twin(tracks)
    if collective:
        from jelly_sim_node.twin.fit.collective import infer_collective, summaries_of

        log(f"collective parameters by ABC-SMC: {', '.join(collective)} ...")
        fit.collective = infer_collective(
            summaries_of(twin_tracks, fitted), fitted, collective, fps=tank.fps,
            duration=tank.duration, seed=seed, log=log, **(collective_options or {}))
        fit.rows += collective_rows(fit.collective, fitted)
        fit.config = fitted.updated(config_updates(fit.rows))
    if quality:
        from jelly_sim_node.twin.fit.quality import fit_quality

        log("fit quality: twin runs of the fitted and the base config ...")
        fit.quality = fit_quality(
            twin_tracks, tank.geometry(), fit.config, base_in_tank, runs=quality_runs,
            seed=seed, targeted=targeted_statistics(fit),
            observables=Observables(tank.geometry(),
                                    cluster_radius=cluster_radius(twin_tracks, tank.size)))
        worse = [name for name, better in fit.quality.improved.items() if not better]
        if worse:
            fit.notes.append(f"the fitted twin is not closer to the tracks than the base on "
                             f"{', '.join(worse)}, which the fit targets: the model does not "
                             "capture these animals there (see the report's quality group)")
    fit.wall_time = wallclock.perf_counter() - t0
    return fit


def collective_rows(collective, fitted: Config) -> list[ParameterEstimate]:
    """The posterior of each inferred key as a row: its median and 90 % interval; not
    identified (the config keeps its value) when the interval spans more than
    ``MAX_POSTERIOR_SHARE`` of the prior's range."""
    from jelly_sim_node.twin.fit.collective import INTERVAL, METHOD

    table = parameter_table()
    rows = []
    for key, e in collective.estimates.items():
        lo, hi = collective.prior[key]
        share = (e.high - e.low) / (hi - lo)
        symbol, unit = key.split(".")[1], table[key]["unit"]
        method = (f"{METHOD}; {collective.total_simulations} simulations, "
                  f"{collective.generations} generations")
        if share > MAX_POSTERIOR_SHARE:
            rows.append(estimate(
                table[key]["doc"], symbol, fitted.get(key), None, unit, method, key,
                identified=False, confidence=INTERVAL,
                reason=f"the {INTERVAL:.0%} posterior spans {share:.0%} of the prior "
                       f"{lo:g}..{hi:g}"))
        else:
            rows.append(estimate(table[key]["doc"], symbol, e.median, e.interval, unit,
                                 method, key, confidence=INTERVAL))
    return rows


def targeted_statistics(fit: TankFit) -> tuple[str, ...]:
    """The statistics the fit changed a parameter of, beyond the data's uncertainty (the
    base's value outside the fitted interval): the individual ones through V0 and the
    heading dynamics, the wall distances through the wall turning, the nearest neighbours
    through R_i; the collective ones when the collective parameters were inferred."""
    acts_on = (("V0", ("speed", "msd")), ("tau_p", ("heading_autocorrelation", "msd")),
               ("lambda_theta", ("heading_autocorrelation",)), ("kappa", ("wall_distance",)),
               ("R_i", ("nearest_neighbour_distance",)))
    base = {"V0": fit.base.swimming.v0, "lambda_theta": fit.base.noise.lambda_theta,
            "tau_p": fit.base.noise.lambda_theta ** 2 / fit.base.noise.d_theta,
            "kappa": fit.base.walls.turning_rate,
            "R_i": fit.base.repulsion.interaction_radius}
    names: list[str] = []
    for symbol, statistics in acts_on:
        row = fit.row(symbol)
        if row.identified and not row.low <= base[symbol] <= row.high:
            names += [n for n in statistics if n not in names]
    if fit.collective is not None:
        names += [n for n in COLLECTIVE if n not in names]
    return tuple(names)


def cluster_radius(tracks: Tracks, tank_size: float, frames: int = 20) -> float:
    """R_c of the fit's statistics (`cluster_radius_of`) from ``frames`` frames spread over
    the recording, in a tank of ``tank_size`` [m]."""
    picks = np.linspace(0, tracks.n_frames - 1, min(frames, tracks.n_frames)).astype(int)
    return cluster_radius_of([tracks.positions[k] for k in picks], tank_size)


def cluster_radius_of(frames: Iterable[np.ndarray], tank_size: float) -> float:
    """R_c [m] of frames of positions (n, 2) (NaN rows: lost tracks) in a tank of edge
    ``tank_size`` [m]: the paper's for its tank size, or 1.5 x the animals' median
    nearest-neighbour distance when that is smaller (a school of fish is packed far more
    densely than the paper's swarms)."""
    nearest = []
    for frame in frames:
        points = frame[np.isfinite(frame).all(axis=1)]
        if points.shape[0] > 1:
            nearest.append(cKDTree(points).query(points, k=2)[0][:, 1])
    radius = default_cluster_radius(tank_size)
    if nearest:
        radius = min(radius, 1.5 * float(np.median(np.concatenate(nearest))))
    return radius


def _tank_rows(tank: TwinTank) -> list[ParameterEstimate]:
    seen = f"median per frame of the animals seen ({tank.animals_range[0]}-" \
           f"{tank.animals_range[1]})"
    return [
        estimate("number of animals", "N", tank.animals, None, "1", seen, "agents.n"),
        estimate("initial box", "", tank.init_box, None, "m",
                 "extent of the first frame's animals (1-99 % quantiles)", "agents.init_box"),
        estimate("tank edge with its wall cells", "", tank.size, None, "m",
                 f"the tank's {tank.inner_size:g} m plus a wall cell each side; cell: "
                 f"{tank.cell_rule}", "tank.size"),
        estimate("cells across", "", tank.cells, None, "1", tank.cell_rule, "tank.cells"),
        estimate("recording span", "", tank.duration, None, "s",
                 f"frames x 1/fps ({tank.fps:g} fps)", "run.duration"),
    ]
