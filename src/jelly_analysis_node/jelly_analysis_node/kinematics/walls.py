"""Wall turning from tracked animals: how far from a wall animals start turning away, and how
fast they turn there (paper Appendix A; MODEL.md "Agents", wall turning).

Model: near a wall the heading obeys d theta/dt = kappa sin(theta - delta_n), delta_n the
direction toward the wall and kappa = pi rad/s in the paper, which turns an animal to
delta_n + pi; far from walls kappa = 0. In the simulator "near" means a solid cell among
the four nearest cell centres, which is a distance below dx/2 from a straight wall; this
estimator does not assume it.

Estimator (:class:`WallTurning`), in two steps:

1. The onset distance d*. Per animal segment (`segments.split_segments`; short gaps bridged
   linearly), the heading theta_k is the direction of the displacement over
   ``heading_window`` around frame k, the turning rate omega_k the change of heading
   between the windows just before and just after it (no position shared with theta_k, so
   their noise is independent), delta_n the direction from the animal to the nearest point
   of a solid cell and d_k that distance. The step model omega = c sin(theta - delta_n)
   [d < d*], 0 beyond, is fitted by least squares: for each d* on a grid, c is the
   regression through the origin over the samples closer than d*, and d* is where that fit
   explains most. (c itself is not the turning rate: the windows smooth a turn that lasts
   about as long, and straddle the zone's edge.)
2. The turning rate kappa, from passages through the zone along one wall. Along a straight
   wall the model integrates exactly: psi = theta - delta_n obeys tan(|psi|/2) growing as
   e^(kappa t). A passage is found where the distance of the smoothed path (tracker noise
   would cut one passage into many) dips below d*; straight lines fitted to ``chord`` s of
   path before and after it, clear of the smoothing's reach, give the headings in and out
   and, extrapolated to the distance d*, the times in and out (smoothing would shorten a
   passage: its turn is tighter than the smoothing). Each passage gives
   kappa = (log tan(|psi_out|/2) - log tan(|psi_in|/2)) / T_in; kappa is their median
   (a short passage makes a wild ratio; a sum of changes over a sum of times is dragged
   by the few animals that linger). Passages whose wall direction turns (corners) are
   left out.

Intervals: 95 %, percentile bootstrap over animals; the interval of d* is widened on both
sides by the distance an animal swims in half a heading window (the heading's position is
known no better than that).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from jelly_analysis_node.kinematics.segments import (
    Estimator,
    heading_window_segments,
    percentile_interval,
)
from jelly_analysis_node.statistics import TankGeometry
from jelly_analysis_node.tracking import Tracks

#: Fewest samples closer than the onset distance for an estimate.
MIN_NEAR_SAMPLES = 100
#: Spacing of the (heading, turning rate) samples of the onset fit [s].
SAMPLE_INTERVAL = 0.1
#: Fewest passages through the turning zone for a turning rate.
MIN_PASSAGES = 20
#: Largest change of the wall direction delta_n over a passage [rad]: more is a corner.
MAX_NORMAL_CHANGE = 0.3


@dataclass(frozen=True)
class WallTurningEstimate:
    """Onset distance and turning rate fitted to a recording; NaN when not identified."""

    onset_distance: float  # d* [m], from the face of the nearest solid cell
    onset_interval: tuple[float, float]
    turning_rate: float  # kappa [rad/s], pi in the paper
    turning_interval: tuple[float, float]
    identified: bool
    mean_speed: float  # [m/s], over the samples used
    resolution: float  # the widening of the onset interval [m]
    n_animals: int
    n_segments: int
    n_samples: int  # (heading, turning rate) samples
    n_near: int  # of them closer than d*
    n_passages: int  # passages through the zone along one wall, for kappa
    reason: str = ""


def wall_distances(points: np.ndarray, tank: TankGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(distance [m], direction delta_n [rad]) from each of ``points`` (n, 2) to the nearest
    point of a solid cell; distance 0 inside one."""
    dx = tank.dx
    j, i = np.nonzero(tank.solid)
    centres = np.column_stack([(i + 0.5) * dx, (j + 0.5) * dx])
    k = min(9, centres.shape[0])
    _, near = cKDTree(centres).query(points, k=k)
    near = near.reshape(points.shape[0], k)
    c = centres[near]  # (n, k, 2)
    nearest = np.clip(points[:, None, :], c - dx / 2, c + dx / 2)
    offset = nearest - points[:, None, :]
    dist = np.hypot(offset[..., 0], offset[..., 1])
    best = np.argmin(dist, axis=1)
    rows = np.arange(points.shape[0])
    off = offset[rows, best]
    return dist[rows, best], np.arctan2(off[:, 1], off[:, 0])


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class WallTurning(Estimator):
    """Wall-turning onset distance and rate from tracks (see the module doc).

    Args:
        tank: the tank geometry (size and solid mask), positions in its frame [m].
        heading_window: span of the displacement that gives a heading [s] (default 0.6).
        max_distance: largest onset distance searched [m] (default 2).
        distance_step: grid of the search [m] (default 0.01).
        max_gap: longest run of missing frames inside a segment [s] (default 1).
        chord: span of the straight path before and after a passage whose direction gives
            the headings in and out [s] (default 1).
        distance_smoothing: running mean of the positions that time a passage [s] (default
            0.5; tracker noise would otherwise cut a passage into many).
        n_bootstrap: bootstrap resamples over animals (default 300).
        seed: of the bootstrap.
    """

    def __init__(self, tank: TankGeometry, *, heading_window: float = 0.6,
                 max_distance: float = 2.0, distance_step: float = 0.01, max_gap: float = 1.0,
                 chord: float = 1.0, distance_smoothing: float = 0.5, n_bootstrap: int = 300,
                 seed: int = 0) -> None:
        if not (heading_window > 0 and max_distance > distance_step > 0 and max_gap >= 0):
            raise ValueError("heading_window and distance_step must be positive, "
                             "max_distance above distance_step, max_gap >= 0")
        self.tank = tank
        self.heading_window = float(heading_window)
        self.max_distance = float(max_distance)
        self.distance_step = float(distance_step)
        self.max_gap = float(max_gap)
        self.chord = float(chord)
        self.distance_smoothing = float(distance_smoothing)
        self.n_bootstrap = int(n_bootstrap)
        self.seed = int(seed)

    def compute(self, tracks: Tracks) -> WallTurning:
        """Fits the wall turning to ``tracks`` (calibrated to metres, with a frame rate)."""
        dt, half, segments = heading_window_segments(
            tracks, "the wall-turning fit", self.heading_window, self.max_gap, 4, 1)
        # Samples SAMPLE_INTERVAL apart: closer ones repeat the same overlapping windows.
        stride = max(1, round(SAMPLE_INTERVAL / dt))
        animal, dist, sine, rate, speed = [], [], [], [], []
        paths = []
        for seg in segments:
            p = tracks.positions[seg.start:seg.stop, seg.animal]
            n = p.shape[0]
            ok = np.isfinite(p[:, 0])
            k = np.arange(n)
            p = np.column_stack([np.interp(k, k[ok], p[ok, c]) for c in range(2)])
            paths.append((seg.animal, p))
            centre = np.arange(2 * half, n - 2 * half, stride)
            centre = centre[ok[centre]]
            if centre.size == 0:
                continue
            shift = p[centre + half] - p[centre - half]
            heading = np.arctan2(shift[:, 1], shift[:, 0])
            after = p[centre + 2 * half] - p[centre]
            before = p[centre] - p[centre - 2 * half]
            turn = _wrap(np.arctan2(after[:, 1], after[:, 0])
                         - np.arctan2(before[:, 1], before[:, 0])) / (2 * half * dt)
            d, delta_n = wall_distances(p[centre], self.tank)
            animal.append(np.full(centre.size, seg.animal))
            dist.append(d)
            sine.append(np.sin(heading - delta_n))
            rate.append(turn)
            speed.append(np.hypot(shift[:, 0], shift[:, 1]) / (2 * half * dt))
        nan2 = (math.nan, math.nan)
        if not animal:
            self._result = WallTurningEstimate(
                math.nan, nan2, math.nan, nan2, False, math.nan, math.nan, 0,
                len(segments), 0, 0, 0, "no segment long enough for a heading window")
            return self
        animal, dist, sine, rate, speed = map(np.concatenate, (animal, dist, sine, rate, speed))
        grid = np.arange(self.distance_step, self.max_distance + self.distance_step / 2,
                         self.distance_step)
        order = np.argsort(dist)
        mean_speed = float(np.mean(speed))
        resolution = mean_speed * self.heading_window / 2.0
        onset, n_near = _step_fit(dist[order], sine[order], rate[order], grid)
        owner, passage_rate = self._passages(paths, onset, dt)
        kappa = float(np.median(passage_rate)) if passage_rate.size else math.nan
        ids = np.unique(animal)
        members = [np.nonzero(animal == a)[0] for a in ids]
        crossings = [np.nonzero(owner == a)[0] for a in ids]
        rng = np.random.default_rng(self.seed)
        boot = np.full((self.n_bootstrap, 2), np.nan)
        for b in range(self.n_bootstrap):
            pick = rng.integers(0, ids.size, ids.size)
            sel = np.concatenate([members[q] for q in pick])
            o = np.argsort(dist[sel])
            boot[b, 0] = _step_fit(dist[sel][o], sine[sel][o], rate[sel][o], grid)[0]
            mine = np.concatenate([crossings[q] for q in pick])
            if mine.size:
                boot[b, 1] = np.median(passage_rate[mine])
        (lo_onset, hi_onset), (lo_rate, hi_rate) = (percentile_interval(boot[:, 0]),
                                                     percentile_interval(boot[:, 1]))
        reason = ""
        if n_near < MIN_NEAR_SAMPLES:
            reason = (f"only {n_near} samples within the onset distance (need "
                      f"{MIN_NEAR_SAMPLES}): too few wall encounters")
        elif passage_rate.size < MIN_PASSAGES:
            reason = (f"only {passage_rate.size} passages through the turning zone along "
                      f"one wall (need {MIN_PASSAGES})")
        elif not lo_rate > 0:
            reason = "no turning away from walls: the turning rate's interval reaches 0"
        identified = not reason
        self._result = WallTurningEstimate(
            onset_distance=onset if identified else math.nan,
            onset_interval=(lo_onset - resolution, hi_onset + resolution)
            if identified else nan2,
            turning_rate=kappa if identified else math.nan,
            turning_interval=(lo_rate, hi_rate) if identified else nan2,
            identified=identified, mean_speed=mean_speed, resolution=resolution,
            n_animals=int(ids.size), n_segments=len(segments), n_samples=int(dist.size),
            n_near=int(n_near), n_passages=int(passage_rate.size), reason=reason)
        return self

    def _passages(self, paths: list[tuple[int, np.ndarray]], onset: float,
                  dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(animal, kappa) of each passage through the zone closer than ``onset`` along one
        wall: kappa = (log tan(|psi_out|/2) - log tan(|psi_in|/2)) / T_in."""
        chord = max(1, round(self.chord / dt))
        smooth = max(1, round(self.distance_smoothing / dt))
        margin = smooth // 2 + 1
        owner, rates = [], []
        for animal, p in paths:
            n = p.shape[0]
            if n < 2 * (chord + margin) + 3:
                continue
            d, delta_n = wall_distances(ndimage.uniform_filter1d(p, smooth, axis=0,
                                                                 mode="nearest"), self.tank)
            near = (d < onset).astype(np.int8)
            entries = np.nonzero(np.diff(near) == 1)[0] + 1
            exits = np.nonzero(np.diff(near) == -1)[0] + 1
            for a in entries:
                later = exits[exits > a]
                if later.size == 0:
                    break
                b = int(later[0])
                if a - 1 - chord < 0 or b + chord >= n:
                    continue
                if abs(_wrap(delta_n[a] - delta_n[b - 1])) > MAX_NORMAL_CHANGE:
                    continue  # a corner: the normal turns during the passage
                # Straight paths outside the zone, clear of the smoothing's reach.
                lo_in, hi_in = a - 1 - margin - chord, a - margin
                lo_out, hi_out = b + margin, b + margin + chord + 1
                if lo_in < 0 or hi_out > n:
                    continue
                normal = np.array([math.cos(delta_n[a]), math.sin(delta_n[a])])
                t_in, psi_in = _crossing(p, lo_in, hi_in, dt, onset, normal, self.tank)
                t_out, psi_out = _crossing(p, lo_out, hi_out, dt, onset, normal, self.tank)
                if t_out > t_in:
                    psi_in, psi_out = np.clip([psi_in, psi_out], 0.02, math.pi - 0.02)
                    owner.append(animal)
                    rates.append((math.log(math.tan(psi_out / 2))
                                  - math.log(math.tan(psi_in / 2))) / (t_out - t_in))
        return np.array(owner, dtype=np.int64), np.array(rates)


def _crossing(p: np.ndarray, lo: int, hi: int, dt: float, onset: float, normal: np.ndarray,
              tank: TankGeometry) -> tuple[float, float]:
    """(time [s], |psi|) where the straight line fitted to frames [lo, hi) of the path ``p``
    reaches the distance ``onset`` from the wall whose direction is ``normal``, and the
    angle between that line's direction and ``normal``."""
    t = np.arange(lo, hi) * dt
    t_mid = t.mean()
    velocity = np.polyfit(t - t_mid, p[lo:hi], 1)[0]
    centre = p[lo:hi].mean(axis=0)
    distance = wall_distances(centre[None, :], tank)[0][0]
    toward = float(velocity @ normal)  # speed toward the wall
    psi = abs(math.atan2(velocity[0] * normal[1] - velocity[1] * normal[0], toward))
    if toward == 0:
        return math.nan, psi
    return t_mid + (distance - onset) / toward, psi


def _step_fit(dist: np.ndarray, sine: np.ndarray, rate: np.ndarray,
              grid: np.ndarray) -> tuple[float, int]:
    """(d*, samples closer than d*) of the step model, samples sorted by distance."""
    sxy = np.concatenate([[0.0], np.cumsum(sine * rate)])
    sxx = np.concatenate([[0.0], np.cumsum(sine * sine)])
    count = np.searchsorted(dist, grid)
    explained = np.where(sxx[count] > 0, sxy[count] ** 2 / np.maximum(sxx[count], 1e-300), 0)
    explained = np.where(sxy[count] < 0, 0.0, explained)  # turning away, not toward
    best = int(np.argmax(explained))
    return float(grid[best]), int(count[best])
