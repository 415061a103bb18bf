"""Online calibration of the twin: the observed frames of the last ``window`` seconds as a
`Tracks` table (`ObservedWindow`), its kinematic fit (`fit_window`, with the estimators of
``jelly-sim fit``: `kinematics_fit.fit_kinematics`) as estimates by config key, and the rule
that says which of them move a running twin's parameters (`moved_beyond`). ROS-free: the fit
node (``ros/fit_node.py``) fills the window from /jelly/observed/agents and runs `fit_window`
in a worker process.

Window. Frames are kept by their stamps: those within ``window`` seconds of the newest. The
frame rate is that of the stamps (their median interval); each frame takes the row of its
stamp on that grid, so a frame lost on the way is a row of NaN (a gap), as in a tracking
file, and each id is a column. A stamp earlier than the newest starts the window again (a new
recording, or a clock that was reset).

Coordinates. Frames arrive in the twin's coordinates (the frame of /jelly/tank, whose walls
are a ring of solid cells); the fit reads tank metres, walls at 0 and the tank's inner size
L: ``tracks(origin)`` subtracts ``origin``, the fluid's south-west corner (`fluid_box`: the
wall cell dx in the simulator's tanks).

Cost. The fit's cost grows with the animals and the frames: `fit_window` fits at most
``max_animals`` of the window's tracks, drawn at random (the intervals widen accordingly; N
counts every animal seen). Frames are not thinned: without a low-pass filter first, thinning
aliases fast motion (a fish's tail beat) into the bell pulse's band of the speed spectrum.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from jelly_analysis_node.tracking.tracks import QAReport, Tracks
from jelly_sim_node.params import Config
from jelly_sim_node.twin.fit.estimates import ParameterEstimate
from jelly_sim_node.twin.fit.kinematics_fit import fit_kinematics
from jelly_sim_node.twin.fit.pipeline import check_tracks
from jelly_sim_node.twin.fit.tank import animals_per_frame

#: Rows of the window's table per frame received, at most: more means stamps that are no
#: frame rate (a burst of frames among long silences), whose table would be mostly empty.
MAX_ROWS_PER_FRAME = 10


class Estimate(NamedTuple):
    """An identified estimate and its interval (95 %; NaN when it has none)."""

    value: float
    low: float
    high: float


def fluid_box(solid: np.ndarray, dx: float, origin: Sequence[float] = (0.0, 0.0)
              ) -> tuple[tuple[float, float], float]:
    """The south-west corner [m] and the edge L [m] of the fluid's bounding box in a tank mask
    (``solid`` (ny, nx), row 0 south, cells of edge ``dx``, cell (0, 0) at ``origin``): the
    tank between its walls. ValueError if no cell is fluid or the box is not square."""
    fluid = ~np.asarray(solid, dtype=bool)
    rows, cols = np.nonzero(fluid.any(axis=1))[0], np.nonzero(fluid.any(axis=0))[0]
    if rows.size == 0:
        raise ValueError("the tank has no fluid cell")
    width, height = (cols[-1] - cols[0] + 1) * dx, (rows[-1] - rows[0] + 1) * dx
    if not math.isclose(width, height, rel_tol=1e-6):
        raise ValueError(f"the tank's fluid spans {width:g} x {height:g} m; the twin's tank "
                         "is square")
    return (float(origin[0] + cols[0] * dx), float(origin[1] + rows[0] * dx)), float(width)


class ObservedWindow:
    """The observed frames of the last ``window`` seconds (see module doc); ``restarts``,
    ``repeated`` (frames that replaced one of the same stamp) and ``duplicate_ids`` (points
    of an id seen twice in a frame; the first is kept) count what was not kept as sent."""

    def __init__(self, window: float = 30.0) -> None:
        if not (window > 0 and math.isfinite(window)):
            raise ValueError(f"the window must be a positive number of seconds, got {window}")
        self.window = float(window)
        self._frames: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self.restarts = self.repeated = self.duplicate_ids = 0

    def add(self, stamp: float, ids: np.ndarray, positions: np.ndarray) -> None:
        """One frame at ``stamp`` [s]: ``ids`` (m,) and ``positions`` (m, 2); points without a
        finite position are missing."""
        xy = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        ok = np.isfinite(xy).all(axis=1)
        seen, first = np.unique(np.asarray(ids, dtype=np.int64)[ok], return_index=True)
        self.duplicate_ids += int(ok.sum()) - seen.size
        if self._frames and stamp <= self._frames[-1][0]:
            if stamp == self._frames[-1][0]:
                self.repeated += 1
                self._frames.pop()
            else:
                self.restarts += 1
                self._frames.clear()
        self._frames.append((float(stamp), seen, xy[ok][first]))
        while self._frames[0][0] < stamp - self.window:
            self._frames.popleft()

    @property
    def n_frames(self) -> int:
        return len(self._frames)

    @property
    def newest(self) -> float:
        """The newest frame's stamp [s] (NaN while empty)."""
        return self._frames[-1][0] if self._frames else math.nan

    @property
    def span(self) -> float:
        """From the oldest frame's stamp to the newest [s] (0 while fewer than 2)."""
        return self._frames[-1][0] - self._frames[0][0] if self._frames else 0.0

    @property
    def fps(self) -> float:
        """Frames per second of the stamps: 1 / their median interval (NaN below 2 frames)."""
        if len(self._frames) < 2:
            return math.nan
        return 1.0 / float(np.median(np.diff([f[0] for f in self._frames])))

    def tracks(self, origin: Sequence[float] = (0.0, 0.0),
               source: str = "observed window") -> Tracks:
        """The window as a `Tracks` table in metres from ``origin`` (the tank's fluid corner:
        tank metres), one row per frame interval from the oldest frame, one column per id.
        ValueError for fewer than 2 frames or stamps that are no frame rate."""
        if len(self._frames) < 2:
            raise ValueError(f"{source}: {len(self._frames)} frame in the window, a table "
                             "needs 2")
        stamps = np.array([f[0] for f in self._frames])
        fps = self.fps
        row = np.round((stamps - stamps[0]) * fps).astype(np.int64)
        n_rows = int(row[-1]) + 1
        if n_rows > MAX_ROWS_PER_FRAME * stamps.size:
            raise ValueError(f"{source}: the stamps of {stamps.size} frames are no frame rate "
                             f"(their median interval {1 / fps:.3g} s spans {n_rows} rows)")
        ids = np.unique(np.concatenate([f[1] for f in self._frames]))
        positions = np.full((n_rows, ids.size, 2), np.nan)
        shift = np.asarray(origin, dtype=np.float64)
        for k, (_, seen, xy) in zip(row, self._frames):
            positions[k, np.searchsorted(ids, seen)] = xy - shift
        index = np.arange(n_rows)
        observed = int(np.isfinite(positions[..., 0]).sum())
        qa = QAReport(source, "ros", n_frames=n_rows, n_ids=ids.size, observed_points=observed,
                      missing_points=n_rows * ids.size - observed)
        return Tracks(frames=index, time=stamps[0] + index / fps, ids=ids, positions=positions,
                      fps=fps, units="m", format="ros", source=source, qa=qa)


@dataclass(frozen=True)
class WindowFit:
    """The kinematic fit of a window: every row (`ParameterEstimate`, the report's), the
    identified ones with a config key as ``estimates``, the swarm and what was fitted."""

    rows: list[ParameterEstimate]
    estimates: dict[str, Estimate]
    animals: int  # N: median per frame of the animals seen
    inner_size: float  # L [m]
    fps: float  # of the window's stamps
    span: float  # [s] from the first row to the last
    fitted_animals: int
    free_fraction: float  # of the points the heading fit used
    position_noise: float  # sigma [m], the tracker's (NaN if not identified)
    notes: list[str]
    wall_time: float  # [s] of the fit

    @property
    def not_identified(self) -> dict[str, str]:
        """{config key: the reason} of the keys the data do not identify."""
        return {r.config_key: r.reason for r in self.rows
                if r.config_key and not r.identified}

    def quality(self) -> dict[str, float | int | str]:
        """The fit's quality in numbers (for /diagnostics and logs)."""
        return {"identified": len(self.estimates), "not_identified": len(self.not_identified),
                "free_swimming_fraction": self.free_fraction,
                "tracker_noise_sigma": self.position_noise, "notes": "; ".join(self.notes)}


def estimates_of(rows: Sequence[ParameterEstimate]) -> dict[str, Estimate]:
    """The identified rows that set a config key, as {key: (value, low, high)}."""
    return {r.config_key: Estimate(float(r.value), r.low, r.high)
            for r in rows if r.identified and r.config_key}


def some_animals(tracks: Tracks, max_animals: int | None, seed: int) -> Tracks:
    """``tracks`` with at most ``max_animals`` of its ids, drawn at random (all if None)."""
    if max_animals is None or tracks.n_ids <= max_animals:
        return tracks
    keep = np.sort(np.random.default_rng(seed).choice(tracks.n_ids, max_animals, replace=False))
    return replace(tracks, ids=tracks.ids[keep], positions=tracks.positions[:, keep])


def fit_window(tracks: Tracks, inner_size: float, base: Config, *, seed: int = 0,
               n_bootstrap: int = 4, max_animals: int | None = 100,
               fit_pulse: bool = True) -> WindowFit:
    """The kinematic fit of ``tracks`` (a window, tank metres, walls at 0 and ``inner_size``)
    with at most ``max_animals`` of its animals; what the data do not identify keeps
    ``base``'s value; without ``fit_pulse`` the base's bell pulse is held. FitError (a
    ValueError) names tracks it cannot use."""
    start = time.perf_counter()
    if max_animals is not None and max_animals < 2:
        raise ValueError(f"max_animals must be None or >= 2 (the intervals resample animals), "
                         f"got {max_animals}")
    check_tracks(tracks)
    fitted = some_animals(tracks, max_animals, seed)
    seen = animals_per_frame(tracks)
    fit = fit_kinematics(fitted, inner_size, base, seed=seed, n_bootstrap=n_bootstrap,
                         fit_pulse=fit_pulse, log=lambda _: None)
    sigma = next(r for r in fit.rows if r.symbol == "sigma")
    notes = list(fit.notes)
    if fitted.n_ids < tracks.n_ids:
        notes.append(f"{fitted.n_ids} of the {tracks.n_ids} tracks fitted, drawn at random "
                     "(max_animals)")
    return WindowFit(
        rows=fit.rows, estimates=estimates_of(fit.rows),
        animals=round(float(np.median(seen[seen > 0]))), inner_size=float(inner_size),
        fps=float(tracks.fps), span=(tracks.n_frames - 1) / float(tracks.fps),
        fitted_animals=fitted.n_ids,
        free_fraction=fit.free_fraction,
        position_noise=float(sigma.value) if sigma.identified else math.nan, notes=notes,
        wall_time=time.perf_counter() - start)


def moved_beyond(estimates: Mapping[str, Estimate], current: Mapping[str, float]
                 ) -> dict[str, float]:
    """The estimates {key: value} whose key's ``current`` value lies outside the estimate's
    interval: those the data contradict. A value inside stays (no churn of the parameters on
    the noise between windows); an estimate without an interval, or a key ``current`` lacks,
    moves nothing."""
    moved = {}
    for key, e in estimates.items():
        if key in current and math.isfinite(e.low) and math.isfinite(e.high) \
                and not e.low <= current[key] <= e.high:
            moved[key] = e.value
    return moved
