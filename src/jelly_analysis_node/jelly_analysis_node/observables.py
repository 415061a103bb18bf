"""Observables of a tracked or simulated tank: the statistics a twin is compared on, each a
curve, computed from positions alone (the same way for tracks and twin runs), and one
scale-free distance per statistic between an observed and a simulated set.

Settings in :class:`Observables`, ``compute(tracks)`` returns self, ``.result`` is an
:class:`ObservablesResult` whose ``curves`` map each name to a :class:`Curve`; its
``summaries`` are the flat vectors a simulation-based inference compares, and
:func:`distances` gives one number per statistic.

Kinematics come from chords: the displacement d_k = x(k + c) - x(k) over ``chord`` s
(c frames), long enough that the tracker's position noise (~1 cm) is small against it. Frame
statistics are taken every ``frame_interval`` s (their cost is per frame; consecutive frames
repeat each other).

Individual (:data:`INDIVIDUAL`):

- ``speed``: the distribution of chord speeds |d_k| / (c dt) [m/s], all animals and frames.
- ``heading_autocorrelation``: C(tau) = < e_k . e_(k+tau) > [1], e_k = d_k / |d_k| the chord
  heading, at lags tau >= chord (non-overlapping chords, so the noise does not correlate).
  For the model's Ornstein-Uhlenbeck turning it is exp(-(tau - (1 - e^(-lambda tau))/lambda)
  / tau_p), tau_p = lambda^2 / D_theta, far from walls; a chord's heading is about the mean
  heading over it, which shortens the effective lag by chord / 3 for diffusing headings.
- ``msd``: < |x(k + tau) - x(k)|^2 > [m^2] at the same lags (a mean: outliers from id
  switches weigh in).
- ``wall_distance``: the distribution of the distance to the nearest solid face [m]
  (`kinematics.walls.wall_distances`), at the sampled frames.

Collective (:data:`COLLECTIVE`), at the sampled frames:

- ``nearest_neighbour_distance``: the distribution of each animal's distance to its nearest
  neighbour [m].
- ``R``, ``hex``: the paper's R_n [m] and Hex_m [1] (`statistics.measures`) over time.
- ``csd``: the cluster-size distribution rho_c(K) (per cluster, links shorter than R_c,
  `statistics.clusters`), pooled over the sampled frames.
- ``density``: the mean density map [1/m^2] (`statistics.measures.density_map`) on a
  coarse grid of ``density_cells`` a side.
- ``polarisation``: | < e_k >_animals | [1] over time (chords centred on the frame): 1 for
  aligned motion, about 1/sqrt(N) for independent headings.

Curves: a distribution is its quantile function (x the probability levels, y the
quantiles), so that curves of different data share x and the Wasserstein distance is a mean
over x; a lag curve has x the lag [s]; a series x the time since the first frame [s]; the
density map x the cell centres [m] and y the (ny, nx) map.

Distances (:data:`DISTANCE_RULES`, 0 for identical curves, positive otherwise; each about a
fraction, so that they compare side by side):

- distributions: relative Wasserstein-1, mean_p |Q_sim(p) - Q_obs(p)| / mean_p |Q_obs(p)|
  (the central 1 - 1/P of each distribution, P the number of levels: a few outliers do not
  decide it);
- ``msd``: the RMS over lags of ln(MSD_sim / MSD_obs) (it spans decades);
- ``heading_autocorrelation``: the RMS over lags of C_sim - C_obs (already in [-1, 1]);
- series: the RMS over the common times of (y_sim - y_obs), over the mean |y_obs|;
- ``density``: the total variation 1/2 sum |p_sim - p_obs| of the maps as occupancy
  fractions, in [0, 1].
Points where either curve is NaN are left out; NaN if none is left.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from jelly_analysis_node.kinematics.segments import Estimator, check_tracks
from jelly_analysis_node.kinematics.walls import wall_distances
from jelly_analysis_node.statistics.clusters import default_cluster_radius, find_clusters
from jelly_analysis_node.statistics.measures import (
    density_map,
    hexatic_order,
    mean_square_distance,
)
from jelly_analysis_node.statistics.neighbours import M_NEAREST, N_NEAREST, FrameNeighbours
from jelly_analysis_node.statistics.tank import TankGeometry
from jelly_analysis_node.tracking.tracks import Tracks

INDIVIDUAL = ("speed", "heading_autocorrelation", "msd", "wall_distance")
COLLECTIVE = ("nearest_neighbour_distance", "R", "hex", "csd", "density", "polarisation")
NAMES = INDIVIDUAL + COLLECTIVE

#: What each curve is: name -> (kind, long name, unit of y).
STATISTICS: dict[str, tuple[str, str, str]] = {
    "speed": ("distribution", "chord speed", "m/s"),
    "heading_autocorrelation": ("lag", "heading autocorrelation", "1"),
    "msd": ("lag", "mean-squared displacement", "m^2"),
    "wall_distance": ("distribution", "distance to the nearest wall", "m"),
    "nearest_neighbour_distance": ("distribution", "nearest-neighbour distance", "m"),
    "R": ("series", "R_n", "m"),
    "hex": ("series", "Hex_m", "1"),
    "csd": ("distribution", "cluster size (per cluster)", "1"),
    "density": ("map", "mean density", "1/m^2"),
    "polarisation": ("series", "polarisation", "1"),
}
#: The x axis of each kind: (name, unit).
X_AXES = {"distribution": ("probability", "1"), "lag": ("lag", "s"),
          "series": ("time", "s"), "map": ("x", "m")}

#: How :func:`distances` compares each statistic, in words (for reports).
DISTANCE_RULES = {
    "distribution": "relative Wasserstein-1: mean_p |Q_sim - Q_obs| / mean_p |Q_obs|",
    "msd": "RMS over lags of ln(MSD_sim / MSD_obs)",
    "heading_autocorrelation": "RMS over lags of C_sim - C_obs",
    "series": "RMS over time of y_sim - y_obs, over mean |y_obs|",
    "map": "total variation 1/2 sum |p_sim - p_obs| of the occupancy fractions",
}


def distance_rule(name: str) -> str:
    """The rule :func:`distances` uses for statistic ``name``, in words."""
    return DISTANCE_RULES[name] if name in DISTANCE_RULES else DISTANCE_RULES[
        STATISTICS[name][0]]


@dataclass(frozen=True)
class Curve:
    """One statistic as a curve: ``y`` over ``x`` (see the module doc for each kind).

    ``n_samples`` counts the values behind it (chords, points, clusters or frames)."""

    name: str
    kind: str  # "distribution", "lag", "series" or "map"
    x: np.ndarray  # (n,)
    y: np.ndarray  # (n,), or (ny, nx) for a map
    n_samples: int

    @property
    def long_name(self) -> str:
        return STATISTICS[self.name][1]

    @property
    def unit(self) -> str:
        return STATISTICS[self.name][2]

    @property
    def x_name(self) -> str:
        return X_AXES[self.kind][0]

    @property
    def x_unit(self) -> str:
        return X_AXES[self.kind][1]


@dataclass(frozen=True)
class ObservablesResult:
    """The curves of one data set and the settings they were taken with."""

    curves: dict[str, Curve]
    chord: float  # [s], the span of a chord
    frame_interval: float  # [s] between sampled frames
    n_frames_sampled: int
    cluster_radius: float  # R_c [m]
    source: str = ""
    settings: dict[str, float | int] = field(default_factory=dict)

    def summaries(self, names: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """Flat vectors per statistic for simulation-based inference: each curve's y,
        raveled (a map row by row). NaN where a value is undefined."""
        names = self.curves if names is None else names
        return {name: np.ravel(self._curve(name).y) for name in names}

    def _curve(self, name: str) -> Curve:
        if name not in self.curves:
            raise KeyError(f"statistic {name!r} was not computed (have {sorted(self.curves)})")
        return self.curves[name]


class Observables(Estimator):
    """The statistics of :data:`NAMES` from a `Tracks` table (see the module doc).

    Args:
        tank: the tank, positions in its frame [m].
        names: the statistics to compute (default all; :data:`COLLECTIVE` alone is cheap).
        chord: span of a chord [s] (default 1 s: 5 cm at 5 cm/s against 1 cm of noise).
        max_lag: largest lag of the lag curves [s] (default 10 s; lags beyond the data NaN).
        n_lags: lags, logarithmically spaced from the chord to ``max_lag`` (default 16).
        frame_interval: time between the frames of the frame statistics [s] (default 2 s:
            a neighbour query per frame is the cost; animals rearrange over seconds).
        quantiles: probability levels P of a distribution's curve, (i + 1/2) / P (default 50).
        n_nearest: n of R_n (default 6). m_nearest: m of Hex_m (default 24).
        cluster_radius: R_c [m] (default `statistics.clusters.default_cluster_radius`).
        density_cells: cells a side of the density map (default 8: the tank's own grid has
            more cells than a few hundred animals fill; None takes the tank's grid).
    """

    def __init__(self, tank: TankGeometry, *, names: Iterable[str] | None = None,
                 chord: float = 1.0, max_lag: float = 10.0, n_lags: int = 16,
                 frame_interval: float = 2.0, quantiles: int = 50, n_nearest: int = N_NEAREST,
                 m_nearest: int = M_NEAREST, cluster_radius: float | None = None,
                 density_cells: int | None = 8) -> None:
        names = tuple(NAMES if names is None else names)
        unknown = [n for n in names if n not in STATISTICS]
        if unknown:
            raise ValueError(f"unknown statistics {unknown}; known: {list(NAMES)}")
        if not (chord > 0 and max_lag >= chord and frame_interval > 0):
            raise ValueError(f"chord ({chord}) and frame_interval ({frame_interval}) must be "
                             f"positive and max_lag ({max_lag}) at least the chord")
        if n_lags < 1 or quantiles < 2 or n_nearest < 1 or m_nearest < 1:
            raise ValueError("n_lags, n_nearest and m_nearest must be >= 1, quantiles >= 2")
        if cluster_radius is not None and not cluster_radius > 0:
            raise ValueError(f"cluster_radius must be positive, got {cluster_radius}")
        if density_cells is not None and density_cells < 1:
            raise ValueError(f"density_cells must be >= 1, got {density_cells}")
        self.tank = tank
        self.names = names
        self.chord = float(chord)
        self.max_lag = float(max_lag)
        self.n_lags = int(n_lags)
        self.frame_interval = float(frame_interval)
        self.quantiles = int(quantiles)
        self.n_nearest = int(n_nearest)
        self.m_nearest = int(m_nearest)
        self.cluster_radius = float(cluster_radius if cluster_radius is not None
                                    else default_cluster_radius(tank.size))
        cells = tank.cells if density_cells is None else int(density_cells)
        self._density_tank = (tank if cells == tank.cells else
                              TankGeometry(tank.size, np.zeros((cells, cells), dtype=bool)))
        self.levels = (np.arange(self.quantiles) + 0.5) / self.quantiles

    def compute(self, tracks: Tracks) -> Observables:
        """The curves of ``tracks`` (in tank metres, with a frame rate)."""
        fps = float(tracks.fps) if tracks.fps else math.nan
        c = max(1, round(self.chord * fps)) if math.isfinite(fps) else 1
        check_tracks(tracks, "the observables", c + 1)
        pos = tracks.positions
        n = pos.shape[0]
        chords = pos[c:] - pos[:-c]  # (n - c, ids, 2): chord k starts at frame k
        length = np.hypot(chords[..., 0], chords[..., 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            heading = chords / length[..., None]  # NaN for missing or zero-length chords
        stride = max(1, round(self.frame_interval * fps))
        # Sampled frames: every chord centred on one of them exists.
        sampled = np.arange(c // 2, n - (c - c // 2), stride)
        curves: dict[str, Curve] = {}
        want = set(self.names)
        if "speed" in want:
            speeds = length[np.isfinite(length)] * (fps / c)
            curves["speed"] = self._distribution("speed", speeds)
        lags = np.unique(np.geomspace(c, max(c, self.max_lag * fps), self.n_lags).round()
                         ).astype(np.intp)
        if "heading_autocorrelation" in want:
            curves["heading_autocorrelation"] = self._lag_curve(
                "heading_autocorrelation", heading, lags, fps,
                lambda a, b: np.einsum("...i,...i->...", a, b))
        if "msd" in want:
            curves["msd"] = self._lag_curve(
                "msd", pos, lags, fps, lambda a, b: ((b - a) ** 2).sum(axis=-1))
        frame_points = pos[sampled]  # (F, ids, 2)
        times = sampled / fps
        if "wall_distance" in want:
            points = frame_points.reshape(-1, 2)
            points = points[np.isfinite(points).all(axis=1)]
            curves["wall_distance"] = self._distribution(
                "wall_distance", wall_distances(points, self.tank)[0])
        if "polarisation" in want:
            centred = heading[sampled - c // 2]  # (F, ids, 2)
            counts = np.isfinite(centred[..., 0]).sum(axis=1)
            with np.errstate(invalid="ignore"):
                mean = np.nansum(centred, axis=1) / counts[:, None]
            curves["polarisation"] = Curve("polarisation", "series", times,
                                           np.hypot(mean[:, 0], mean[:, 1]), int(counts.size))
        if "density" in want:
            points = frame_points.reshape(-1, 2)
            dmap = density_map(points[np.isfinite(points).all(axis=1)], self._density_tank)
            curves["density"] = Curve("density", "map", self._density_tank.x_centres,
                                      dmap / max(len(sampled), 1), len(sampled))
        if want & {"nearest_neighbour_distance", "R", "hex", "csd"}:
            curves.update(self._neighbour_curves(frame_points, times, want))
        self._result = ObservablesResult(
            curves={name: curves[name] for name in self.names}, chord=c / fps,
            frame_interval=stride / fps, n_frames_sampled=len(sampled),
            cluster_radius=self.cluster_radius, source=tracks.source,
            settings={"max_lag": self.max_lag, "n_lags": self.n_lags,
                      "quantiles": self.quantiles, "n_nearest": self.n_nearest,
                      "m_nearest": self.m_nearest,
                      "density_cells": self._density_tank.cells})
        return self

    def _distribution(self, name: str, values: np.ndarray) -> Curve:
        kind = STATISTICS[name][0]
        method = "inverted_cdf" if name == "csd" else "linear"  # cluster sizes are integers
        y = (np.quantile(values, self.levels, method=method) if values.size
             else np.full(self.levels.size, np.nan))
        return Curve(name, kind, self.levels, y, int(values.size))

    @staticmethod
    def _lag_curve(name: str, series: np.ndarray, lags: np.ndarray, fps: float,
                   pair) -> Curve:
        """< pair(series[k], series[k + lag]) > over every origin k and animal, per lag."""
        y = np.full(lags.size, np.nan)
        count = 0
        for i, lag in enumerate(lags):
            if lag >= series.shape[0]:
                continue
            values = pair(series[:-lag], series[lag:])
            finite = np.isfinite(values)
            if finite.any():
                y[i] = values[finite].mean()
                count += int(finite.sum())
        return Curve(name, "lag", lags / fps, y, count)

    def _neighbour_curves(self, frame_points: np.ndarray, times: np.ndarray,
                          want: set[str]) -> dict[str, Curve]:
        """Nearest-neighbour distances, R, Hex and the CSD of the sampled frames.

        The frames are laid side by side, far enough apart that no neighbour list and no
        cluster link crosses between two, so that one neighbour query serves them all; a
        frame with too few animals for the m nearest would borrow neighbours from the next,
        so then the frames are queried one by one."""
        n_frames = frame_points.shape[0]
        finite = np.isfinite(frame_points).all(axis=-1)
        counts = finite.sum(axis=1)
        k = max(self.n_nearest, self.m_nearest)
        if counts.min() > k:
            # Apart by more than a frame's diagonal (a neighbour at most that far) and R_c.
            span = np.nanmax(frame_points) - np.nanmin(frame_points)
            offset = 3.0 * span + self.cluster_radius + 1.0
            shifted = frame_points + (offset * np.arange(n_frames))[:, None, None] * [1.0, 0.0]
            groups = [(FrameNeighbours(shifted[finite], k_nearest=k),
                       np.repeat(np.arange(n_frames), counts))]
        else:
            groups = [(FrameNeighbours(frame_points[f], k_nearest=k),
                       np.full(frame_points.shape[1], f)) for f in np.flatnonzero(counts)]
        nearest, r2, hex_abs, sizes = [np.empty(0)], [np.empty(0)], [np.empty(0)], [np.empty(0)]
        frames = [np.empty(0, dtype=np.intp)]
        for nb, frame_of_row in groups:  # the frame of each input row
            frames.append(frame_of_row[nb.agent_of_point])  # ... of each point (tree order)
            nearest.append(nb.nearest_distance)
            r2.append(mean_square_distance(nb, self.n_nearest)[1])
            hex_abs.append(np.abs(hexatic_order(nb, self.m_nearest)[1]))
            if "csd" in want:
                sizes.append(find_clusters(nb, self.cluster_radius).sizes)
        frames = np.concatenate(frames)
        curves: dict[str, Curve] = {}
        if "nearest_neighbour_distance" in want:
            values = np.concatenate(nearest)
            curves["nearest_neighbour_distance"] = self._distribution(
                "nearest_neighbour_distance", values[np.isfinite(values)])
        if "R" in want:
            curves["R"] = Curve("R", "series", times,
                                np.sqrt(_mean_by_frame(np.concatenate(r2), frames, n_frames)),
                                n_frames)
        if "hex" in want:
            curves["hex"] = Curve("hex", "series", times,
                                  _mean_by_frame(np.concatenate(hex_abs), frames, n_frames),
                                  n_frames)
        if "csd" in want:
            values = np.concatenate(sizes).astype(np.float64)
            curves["csd"] = self._distribution("csd", values)
        return curves


def _mean_by_frame(values: np.ndarray, frames: np.ndarray, n_frames: int) -> np.ndarray:
    """Mean of the finite ``values`` of each frame, NaN for a frame without any."""
    ok = np.isfinite(values)
    total = np.bincount(frames[ok], weights=values[ok], minlength=n_frames)
    count = np.bincount(frames[ok], minlength=n_frames)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


# ---------------------------------------------------------------- distances


def distances(observed: ObservablesResult, simulated: ObservablesResult,
              names: Iterable[str] | None = None) -> dict[str, float]:
    """One scale-free distance per statistic of ``names`` (default every statistic both
    hold), by the rules of :data:`DISTANCE_RULES`; 0 for identical curves. ValueError when
    two curves of a name do not share their x (other settings, frame rate or tank)."""
    if names is None:
        names = [n for n in observed.curves if n in simulated.curves]
    return {name: curve_distance(observed._curve(name), simulated._curve(name))
            for name in names}


def mean_distances(observed: ObservablesResult, runs: Sequence[ObservablesResult]
                   ) -> dict[str, float]:
    """:func:`distances` of each of ``runs`` (simulations of one config), averaged over the
    runs; NaN ones are left out, NaN if all are."""
    table = np.array([list(distances(observed, run).values()) for run in runs])
    finite = np.isfinite(table)
    mean = np.where(finite, table, 0.0).sum(axis=0) / finite.sum(axis=0).clip(min=1)
    return dict(zip(observed.curves, np.where(finite.any(axis=0), mean, np.nan).tolist(),
                    strict=True))


def curve_distance(observed: Curve, simulated: Curve) -> float:
    """The distance of one statistic (see :func:`distances`)."""
    if observed.name != simulated.name:
        raise ValueError(f"cannot compare {observed.name!r} with {simulated.name!r}")
    obs, sim = observed.y, simulated.y
    if observed.kind == "series":  # over the common times: durations may differ slightly
        m = min(obs.size, sim.size)
        obs, sim = obs[:m], sim[:m]
        same_x = np.allclose(observed.x[:m], simulated.x[:m])
    else:
        same_x = (observed.x.shape == simulated.x.shape and obs.shape == sim.shape
                  and np.allclose(observed.x, simulated.x))
    if not same_x:
        raise ValueError(f"{observed.name}: the curves do not share their x axis (computed "
                         "with other settings, frame rates or tanks)")
    ok = np.isfinite(obs) & np.isfinite(sim)
    if not ok.any():
        return math.nan
    obs, sim = obs[ok], sim[ok]
    if observed.kind == "map":
        total_obs, total_sim = obs.sum(), sim.sum()
        if not (total_obs > 0 and total_sim > 0):
            return math.nan
        return float(0.5 * np.abs(sim / total_sim - obs / total_obs).sum())
    if observed.name == "msd":
        positive = (obs > 0) & (sim > 0)
        if not positive.any():
            return math.nan
        return _rms(np.log(sim[positive] / obs[positive]))
    if observed.name == "heading_autocorrelation":
        return _rms(sim - obs)
    scale = float(np.mean(np.abs(obs)))
    if not scale > 0:
        return 0.0 if np.array_equal(obs, sim) else math.inf
    if observed.kind == "distribution":
        return float(np.mean(np.abs(sim - obs)) / scale)
    return _rms(sim - obs) / scale


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values * values)))


# ---------------------------------------------------------------- the comparison as a dataset


def comparison_dataset(observed: ObservablesResult,
                       simulated: dict[str, Sequence[ObservablesResult]],
                       targeted: Iterable[str] = ()):
    """An ``xarray.Dataset`` of the observed curves, the curves of the runs of each simulated
    set (``{config: [one result per run]}``, e.g. "fitted" and "base") and their distances.

    Layout, for each statistic ``name`` of the observed:
    ``{name}_observed`` (``{name}_x``) and ``{name}_twin`` (``config``, ``run``, ``{name}_x``),
    a map on (``{name}_y``, ``{name}_x``) instead; a series on the observed times (longer runs
    cut, shorter ones NaN-padded). ``distance`` (``config``, ``run``, ``statistic``),
    ``distance_mean`` (``config``, ``statistic``) over the runs, ``targeted`` (``statistic``,
    1 for the statistics a fit targets), ``rule`` and ``kind`` (``statistic``, text)."""
    import xarray as xr

    configs = list(simulated)
    runs = {len(v) for v in simulated.values()}
    if len(runs) != 1 or 0 in runs:
        raise ValueError(f"every simulated set needs the same number (> 0) of runs, got "
                         f"{ {k: len(v) for k, v in simulated.items()} }")
    n_runs = runs.pop()
    names = list(observed.curves)
    targeted = set(targeted)
    unknown = targeted - set(names)
    if unknown:
        raise ValueError(f"targeted statistics {sorted(unknown)} are not among {names}")
    table = np.array([[list(distances(observed, run).values()) for run in simulated[c]]
                      for c in configs])
    ds = xr.Dataset(coords={"config": configs, "run": np.arange(n_runs), "statistic": names})
    for name in names:
        curve = observed.curves[name]
        dims = (f"{name}_y", f"{name}_x") if curve.kind == "map" else (f"{name}_x",)
        twin = np.full((len(configs), n_runs, *curve.y.shape), np.nan)
        for i, c in enumerate(configs):
            for r, run in enumerate(simulated[c]):
                y = run._curve(name).y
                m = min(y.shape[0], curve.y.shape[0])
                twin[i, r, :m] = y[:m]
        attrs = {"long_name": curve.long_name, "units": curve.unit, "kind": curve.kind,
                 "distance": distance_rule(name)}
        ds[f"{name}_observed"] = (dims, curve.y, {**attrs, "n_samples": curve.n_samples})
        ds[f"{name}_twin"] = (("config", "run", *dims), twin, attrs)
        ds.coords[f"{name}_x"] = (f"{name}_x", curve.x,
                                  {"long_name": curve.x_name, "units": curve.x_unit})
        if curve.kind == "map":
            ds.coords[f"{name}_y"] = (f"{name}_y", curve.x, {"long_name": "y", "units": "m"})
    ds["distance"] = (("config", "run", "statistic"), table,
                      {"long_name": "distance of the twin's curve from the observed",
                       "units": "1"})
    mean = [list(mean_distances(observed, simulated[c]).values()) for c in configs]
    ds["distance_mean"] = (("config", "statistic"), np.array(mean),
                           {"long_name": "distance, mean over the runs (NaN ones left out)",
                            "units": "1"})
    ds["targeted"] = ("statistic", np.array([n in targeted for n in names], dtype=np.int8),
                      {"long_name": "1 for the statistics the fit targets"})
    ds["rule"] = ("statistic", [distance_rule(n) for n in names])
    ds["kind"] = ("statistic", [observed.curves[n].kind for n in names])
    ds.attrs.update({"chord_s": observed.chord, "frame_interval_s": observed.frame_interval,
                     "frames_sampled": observed.n_frames_sampled,
                     "cluster_radius_m": observed.cluster_radius, "observed": observed.source,
                     **{f"observables_{k}": v for k, v in observed.settings.items()}})
    return ds
