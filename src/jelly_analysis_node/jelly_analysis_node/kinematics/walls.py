"""Wall turning from tracked animals: how far from a wall animals start turning away, and how
fast they turn there (paper Appendix A; MODEL.md "Agents", wall turning).

Model: near a wall the heading obeys d theta/dt = kappa sin(theta - delta_n), delta_n the
direction toward the wall and kappa = pi rad/s in the paper (the simulator's
``walls.turning_rate``), which turns an animal to delta_n + pi; far from walls kappa = 0.
In the simulator "near" means a solid cell among the four nearest cell centres, which is a
distance below dx/2 from a straight wall; this estimator does not assume it.

Estimator (:class:`WallTurning`), in two steps:

1. The onset distance d*. Per animal segment (`segments.split_segments`; short gaps bridged
   linearly), the heading theta_k is the direction of the displacement over
   ``heading_window`` around frame k, the turning rate omega_k the change of heading
   between the windows just before and just after it (no position shared with theta_k, so
   their noise is independent), delta_n the direction from the animal to the nearest point
   of a solid cell. The turn omega_k sees is the turning of the frames its two windows
   span, weighted by a triangle that peaks at k; so the model is omega_k = c sin(theta_k -
   delta_n) f_k(d*), f_k the triangle-weighted fraction of those frames closer than d* to
   a wall (a sample just outside d* already sees part of a turn: a step in the sample's own
   distance puts d* too far out, the more so the faster the turn). For each d* on a grid, c
   is the regression through the origin, and d* is where that fit explains most: first a
   coarse scan with the step in the sample's distance, then the window model on a fine grid
   (``distance_step``) around it. (c itself is not kappa: the windows average sin over a
   turn.)
2. The turning rate kappa, from passages through the zone closer than d* along one wall.
   Along a straight wall the model integrates exactly: psi = theta - delta_n, signed
   positive to the side the animal turns, obeys tan(psi/2) = tan(psi_in/2) e^(kappa t); with
   chi = pi - psi the angle left to the outward normal, tan(psi_in/2) tan(chi_out/2) =
   e^(-kappa T), T the time in the zone, whatever the speed (a pulsing bell's included). A
   passage is a run of frames surely inside (closer than d* - ``guard``, a few times the
   tracker's noise), from the last frame surely outside (farther than d* + guard) to the
   next one; straight lines fitted to ``chord`` s of path beyond those (the bounding frames
   themselves left out: they are chosen by their noise) give psi_in and chi_out, T is the
   number of frames between closer than d* times the frame interval. The products' errors
   are those of two independent straight paths, signed and centred on zero (|psi| would
   fold the noise of a head-on passage), and T's error (frames the noise puts on the wrong
   side of d*, and the frame grid) is centred too, but enters through an exponential:
   E[e^(-kappa T_obs)] = e^(-kappa T) e^(kappa^2 var_T / 2). So kappa solves the moment
   equation sum tan(psi_in/2) tan(chi_out/2) = sum e^(-kappa T_obs - kappa^2 var_T / 2),
   var_T from the frames' chance of lying on the other side of d* (the position noise) and
   the frame grid. Passages whose wall direction turns (corners) are left out.

T grows by 2 / (normal speed) per unit of d*: at 5 cm/s a millimetre of d* is 0.04 s of a
turn lasting 0.2 to 2 s, so kappa is only as good as d*, and the bootstrap re-estimates
both. Turns much faster than pi rad/s barely enter the zone (a 45-degree approach turns
away within millimetres): few passages go deeper than the guard, those that do were partly
taken there by the noise, and at 10 fps the rate comes out low.

Intervals: 95 %, percentile bootstrap over animals, each replicate refitting d* and then
kappa at its d*; the interval of d* reaches half a grid step beyond the replicates' grid
values (each stands for its grid cell).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special
from scipy.spatial import cKDTree

from jelly_analysis_node.kinematics.segments import (
    Estimator,
    heading_window_segments,
    percentile_interval,
    position_noise,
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
#: A frame is surely inside (outside) the turning zone this many position noises closer
#: (farther) than the onset distance.
GUARD_NOISES = 3.0
#: Step of the coarse onset scan [m], and how many of them either side the fine grid spans.
COARSE_STEP = 0.005
FINE_SPAN = 3
#: Upper end of the turning rate's search [rad/s].
MAX_TURNING_RATE = 100.0


@dataclass(frozen=True)
class WallTurningEstimate:
    """Onset distance and turning rate fitted to a recording; NaN when not identified."""

    onset_distance: float  # d* [m], from the face of the nearest solid cell
    onset_interval: tuple[float, float]
    turning_rate: float  # kappa [rad/s], pi in the paper
    turning_interval: tuple[float, float]
    identified: bool
    mean_speed: float  # [m/s], over the samples used
    position_noise: float  # sigma of the tracker's noise, which sets the guard [m]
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


@dataclass(frozen=True)
class _Samples:
    """The onset fit's (heading, turning rate) samples of one segment."""

    animal: int
    distance: np.ndarray  # (S,) [m] at the sample
    sine: np.ndarray  # (S,) sin(theta - delta_n)
    rate: np.ndarray  # (S,) [rad/s]
    centre: np.ndarray  # (S,) frame of each sample in its path
    path_distance: np.ndarray  # (n,) [m] of every frame of the segment


class WallTurning(Estimator):
    """Wall-turning onset distance and rate from tracks (see the module doc).

    Args:
        tank: the tank geometry (size and solid mask), positions in its frame [m].
        heading_window: span of the displacement that gives a heading [s] (default 0.6).
        max_distance: largest onset distance searched [m] (default 2).
        distance_step: grid of the fine onset search [m] (default 0.001).
        max_gap: longest run of missing frames inside a segment [s] (default 1).
        chord: span of the straight path before and after a passage whose direction gives
            the headings in and out [s] (default 2).
        n_bootstrap: bootstrap resamples over animals (default 300).
        seed: of the bootstrap.
    """

    def __init__(self, tank: TankGeometry, *, heading_window: float = 0.6,
                 max_distance: float = 2.0, distance_step: float = 0.001, max_gap: float = 1.0,
                 chord: float = 2.0, n_bootstrap: int = 300, seed: int = 0) -> None:
        if not (heading_window > 0 and max_distance > COARSE_STEP and distance_step > 0
                and max_gap >= 0 and chord > 0):
            raise ValueError(f"heading_window, distance_step and chord must be positive, "
                             f"max_distance above {COARSE_STEP} m, max_gap >= 0")
        self.tank = tank
        self.heading_window = float(heading_window)
        self.max_distance = float(max_distance)
        self.distance_step = float(distance_step)
        self.max_gap = float(max_gap)
        self.chord = float(chord)
        self.n_bootstrap = int(n_bootstrap)
        self.seed = int(seed)

    def compute(self, tracks: Tracks) -> WallTurning:
        """Fits the wall turning to ``tracks`` (calibrated to metres, with a frame rate)."""
        dt, half, segments = heading_window_segments(
            tracks, "the wall-turning fit", self.heading_window, self.max_gap, 4, 1)
        sigma = position_noise(tracks)
        samples, paths, speeds = self._samples(tracks, segments, dt, half)
        nan2 = (math.nan, math.nan)
        if not samples:
            self._result = WallTurningEstimate(
                math.nan, nan2, math.nan, nan2, False, math.nan, sigma, 0, len(segments), 0,
                0, 0, "no segment long enough for a heading window")
            return self
        dist = np.concatenate([s.distance for s in samples])
        sine = np.concatenate([s.sine for s in samples])
        rate = np.concatenate([s.rate for s in samples])
        order = np.argsort(dist)
        coarse = np.arange(COARSE_STEP, self.max_distance + COARSE_STEP / 2, COARSE_STEP)
        first = _step_fit(dist[order], sine[order], rate[order], coarse)
        grid = np.arange(max(self.distance_step, first - FINE_SPAN * COARSE_STEP),
                         first + FINE_SPAN * COARSE_STEP + self.distance_step / 2,
                         self.distance_step)
        # Per animal, the sums of the window model's regression at every fine d*: a
        # replicate's fit is then their sum over the animals it draws.
        ids = np.unique([s.animal for s in samples])
        slot = {a: q for q, a in enumerate(ids)}
        sxy = np.zeros((ids.size, grid.size))
        sxx = np.zeros((ids.size, grid.size))
        kernel = _triangle(half)
        for s in samples:
            for g, threshold in enumerate(grid):
                inside = (s.path_distance < threshold).astype(np.float64)
                x = s.sine * np.convolve(inside, kernel, mode="same")[s.centre]
                sxy[slot[s.animal], g] += x @ s.rate
                sxx[slot[s.animal], g] += x @ x
        best = _best_onset(sxy.sum(axis=0), sxx.sum(axis=0))
        onset = float(grid[best])
        n_near = int(np.count_nonzero(dist < onset))
        guard = GUARD_NOISES * sigma if math.isfinite(sigma) else 0.0
        passages = self._passages(paths, onset, dt, guard, sigma)
        kappa = passages.turning_rate(onset)
        crossings = [np.nonzero(passages.animal == a)[0] for a in ids]
        rng = np.random.default_rng(self.seed)
        boot = np.full((self.n_bootstrap, 2), np.nan)
        for b in range(self.n_bootstrap):
            pick = rng.integers(0, ids.size, ids.size)
            g = _best_onset(sxy[pick].sum(axis=0), sxx[pick].sum(axis=0))
            boot[b, 0] = grid[g]
            boot[b, 1] = passages.turning_rate(grid[g],
                                               np.concatenate([crossings[q] for q in pick]))
        (lo_onset, hi_onset), (lo_rate, hi_rate) = (percentile_interval(boot[:, 0]),
                                                     percentile_interval(boot[:, 1]))
        reason = ""
        if n_near < MIN_NEAR_SAMPLES:
            reason = (f"only {n_near} samples within the onset distance (need "
                      f"{MIN_NEAR_SAMPLES}): too few wall encounters")
        elif passages.size < MIN_PASSAGES:
            reason = (f"only {passages.size} passages through the turning zone along "
                      f"one wall (need {MIN_PASSAGES})")
        elif not lo_rate > 0:
            reason = "no turning away from walls: the turning rate's interval reaches 0"
        elif best in (0, grid.size - 1) or first >= coarse[-1]:
            reason = (f"the onset distance lies at the edge of its search (up to "
                      f"{self.max_distance:g} m): the animals turn as much far from walls")
        identified = not reason
        self._result = WallTurningEstimate(
            onset_distance=onset if identified else math.nan,
            # Each grid value stands for the cell of the grid around it.
            onset_interval=(lo_onset - self.distance_step / 2, hi_onset + self.distance_step / 2)
            if identified else nan2,
            turning_rate=kappa if identified else math.nan,
            turning_interval=(lo_rate, hi_rate) if identified else nan2,
            identified=identified, mean_speed=float(np.mean(speeds)), position_noise=sigma,
            n_animals=int(ids.size), n_segments=len(segments), n_samples=int(dist.size),
            n_near=n_near, n_passages=int(passages.size), reason=reason)
        return self

    def _samples(self, tracks: Tracks, segments, dt: float, half: int
                 ) -> tuple[list[_Samples], list[tuple[int, np.ndarray]], np.ndarray]:
        """The onset fit's samples, SAMPLE_INTERVAL apart (closer ones repeat the same
        overlapping windows), each segment's path with its gaps bridged, and the speeds."""
        stride = max(1, round(SAMPLE_INTERVAL / dt))
        samples, paths, speeds = [], [], []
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
            d, delta_n = wall_distances(p, self.tank)
            samples.append(_Samples(seg.animal, d[centre],
                                    np.sin(heading - delta_n[centre]), turn, centre, d))
            speeds.append(np.hypot(shift[:, 0], shift[:, 1]) / (2 * half * dt))
        return samples, paths, np.concatenate(speeds) if speeds else np.zeros(0)

    def _passages(self, paths: list[tuple[int, np.ndarray]], onset: float, dt: float,
                  guard: float, sigma: float) -> Passages:
        """The passages through the zone closer than ``onset`` along one wall (see the
        module doc and `Passages`)."""
        chord = max(2, round(self.chord / dt))
        rows, between = [], []
        for animal, p in paths:
            n = p.shape[0]
            d, delta_n = wall_distances(p, self.tank)
            inside = d < onset - guard
            outside = np.nonzero(d > onset + guard)[0]
            cores = np.nonzero(np.diff(inside.astype(np.int8)) == 1)[0] + 1
            done = 0
            for c in cores:
                if c < done:
                    continue  # inside a passage already taken
                before, after = outside[outside < c], outside[outside > c]
                if before.size == 0 or after.size == 0:
                    break
                k_in, k_out = int(before[-1]), int(after[0])
                done = k_out
                lo, hi = k_in - chord, k_out + 1 + chord
                if lo < 0 or hi > n or inside[lo:k_in].any() or inside[k_out + 1:hi].any():
                    continue  # the straight paths would reach into another passage
                if np.abs(_wrap(delta_n[k_in:k_out + 1] - delta_n[k_in])).max() \
                        > MAX_NORMAL_CHANGE:
                    continue  # a corner: the normal turns during the passage
                v_in = np.polyfit(np.arange(lo, k_in) * dt, p[lo:k_in], 1)[0]
                v_out = np.polyfit(np.arange(k_out + 1, hi) * dt, p[k_out + 1:hi], 1)[0]
                normal = np.array([math.cos(delta_n[c]), math.sin(delta_n[c])])
                if not v_in @ normal > 0 > v_out @ normal:
                    continue  # not in, then out
                # The side the animal turns to: its path along the wall through the zone
                # (both end headings of a head-on passage are too close to the normal).
                along = np.array([-normal[1], normal[0]])
                side = math.copysign(1.0, (p[k_out] - p[k_in]) @ along)
                psi_in = math.atan2(side * (v_in @ along), v_in @ normal)
                chi_out = math.atan2(side * (v_out @ along), -(v_out @ normal))
                rows.append((animal, math.tan(psi_in / 2), math.tan(chi_out / 2)))
                between.append(d[k_in + 1:k_out])
        longest = max((b.size for b in between), default=0)
        distances = np.full((len(between), longest), np.inf)
        for q, b in enumerate(between):
            distances[q, :b.size] = b
        data = np.array(rows, dtype=np.float64).reshape(-1, 3)
        return Passages(data[:, 0].astype(np.int64), data[:, 1], data[:, 2], distances, dt,
                        sigma)


@dataclass(frozen=True)
class Passages:
    """Passages through the turning zone along one wall (module doc, step 2), one entry
    each: ``entry`` = tan(psi_in/2) and ``exit`` = tan(chi_out/2), signed, each from its own
    straight path; ``distances`` the wall distances of the frames between the passage's
    bounding frames (inf-padded), from which T is counted at any onset distance."""

    animal: np.ndarray  # (P,) int64: index into Tracks.ids
    entry: np.ndarray  # (P,)
    exit: np.ndarray  # (P,)
    distances: np.ndarray  # (P, L) [m]
    frame_interval: float  # [s]
    position_noise: float  # [m]

    @property
    def size(self) -> int:
        return int(self.animal.size)

    def times(self, onset: float) -> tuple[np.ndarray, np.ndarray]:
        """(T, var_T) [s, s^2] of each passage in the zone closer than ``onset``: the
        frames observed inside, and the variance of that count, from each frame's chance of
        lying on the other side (the position noise) and the frame grid (dt^2 / 12 per
        crossing)."""
        dt = self.frame_interval
        time = dt * np.count_nonzero(self.distances < onset, axis=1)
        if self.position_noise > 0:
            inside = special.ndtr((onset - self.distances) / self.position_noise)
            flips = np.sum(inside * (1.0 - inside), axis=1)
        else:
            flips = 0.0
        return time, dt * dt * (flips + 1.0 / 6.0)

    def turning_rate(self, onset: float, sel: np.ndarray | None = None) -> float:
        """kappa of the passages ``sel`` (all by default; repeats allowed) at ``onset``: the
        root of sum entry exit = sum e^(-kappa T - kappa^2 var_T / 2)."""
        time, var = self.times(onset)
        product = self.entry * self.exit
        if sel is not None:
            time, var, product = time[sel], var[sel], product[sel]
        if product.size == 0:
            return math.nan
        target = float(np.sum(product))

        def excess(kappa: float) -> float:
            return target - float(np.sum(np.exp(-kappa * time - kappa * kappa * var / 2)))

        if excess(0.0) >= 0:
            return 0.0  # no turning
        if excess(MAX_TURNING_RATE) <= 0:
            return MAX_TURNING_RATE
        return float(optimize.brentq(excess, 0.0, MAX_TURNING_RATE, xtol=1e-6))


def _triangle(half: int) -> np.ndarray:
    """The weights by which a turning sample (the heading change between the windows of 2
    ``half`` frames before and after it) sees the turning of each frame it spans."""
    offsets = np.arange(-2 * half, 2 * half + 1)
    weights = (2 * half + 1 - np.abs(offsets)).astype(np.float64)
    return weights / weights.sum()


def _best_onset(sxy: np.ndarray, sxx: np.ndarray) -> int:
    """Index of the d* whose regression explains most, turning away (sxy > 0) only."""
    explained = np.where((sxx > 0) & (sxy > 0), sxy ** 2 / np.maximum(sxx, 1e-300), 0.0)
    return int(np.argmax(explained))


def _step_fit(dist: np.ndarray, sine: np.ndarray, rate: np.ndarray,
              grid: np.ndarray) -> float:
    """d* of the step in the samples' own distance (sorted by it): the coarse scan."""
    sxy = np.concatenate([[0.0], np.cumsum(sine * rate)])
    sxx = np.concatenate([[0.0], np.cumsum(sine * sine)])
    count = np.searchsorted(dist, grid)
    return float(grid[_best_onset(sxy[count], sxx[count])])
