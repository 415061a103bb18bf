"""The interaction radius R_i from the pair correlation g(r) of tracked animals.

Model (MODEL.md "Agents"): agents closer than R_i push apart, I = d_hat (1 - R_i/|d|), and
not at all beyond. A pair that swims into contact stops where the push balances the swimming
(a little inside R_i, the deeper the faster they swim) and stays pressed there while its
headings persist; pairs just outside R_i feel nothing. So g(r) has a hole at small r, a
contact peak of pressed pairs just inside R_i, and falls off that peak most steeply at R_i:
its inner edge depends on the swimming speed, the outer edge only on R_i. The estimate is
the radius of the steepest fall of g beyond its contact peak (g smoothed over ``smoothing``,
the scale of the tracker's noise on a distance; refined between bins by a parabola).

Identified only if g has a contact peak: a hole (g below HOLE_LEVEL of the far level inside
half the peak radius) and a peak above PEAK_LEVEL; animals that do not repel each other, or
too few close pairs (MIN_PAIRS), give "not identified".

Intervals: 95 %, percentile bootstrap over blocks of consecutive frames (``block`` s),
widened on both sides by the resolution of a distance, sqrt(2 sigma^2 + smoothing^2) with
sigma the tracker's position noise: the blur moves the steepest fall of a contact peak that
is narrower than the blur outward by up to about that much, a bias no resampling sees. Pairs
are not independent across animals (each animal is in many pairs) nor across nearby frames
(a pressed pair stays pressed for seconds), so whole stretches of time are resampled; a block
should outlast a contact. Identities are not used: id switches do not matter here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from jelly_analysis_node.kinematics.segments import Estimator, percentile_interval, position_noise
from jelly_analysis_node.tracking import Tracks

#: g must stay below this fraction of its far level inside half the peak radius (a hole).
HOLE_LEVEL = 0.3
#: The contact peak must reach this multiple of the far level.
PEAK_LEVEL = 1.2
#: Fewest pairs within ``max_radius`` over the recording.
MIN_PAIRS = 200


@dataclass(frozen=True)
class ContactEstimate:
    """R_i fitted to a recording; NaN estimate and interval when not identified."""

    interaction_radius: float  # R_i [m]
    interval: tuple[float, float]
    identified: bool
    peak_radius: float  # r of the contact peak of g [m]
    peak_height: float  # g there, over the far level
    hole_level: float  # mean g inside half the peak radius, over the far level
    radii: np.ndarray  # (B,) bin centres [m]
    pair_correlation: np.ndarray  # (B,) smoothed g(r), 1 = the far level
    n_frames: int  # frames with at least two animals
    n_pairs: int  # pairs closer than max_radius, summed over frames
    n_blocks: int
    resolution: float  # the blur of a distance, sqrt(2 sigma^2 + smoothing^2) [m]
    reason: str = ""


class InteractionRadius(Estimator):
    """R_i from the pair correlation (see the module doc).

    Args:
        max_radius: largest pair distance counted [m] (default 2); the far level of g is its
            mean over the outer half, so it should reach well beyond R_i.
        bin_width: of the distance histogram [m] (default 0.005).
        smoothing: Gaussian smoothing of g [m] (default 0.01, about the noise of a distance).
        block: length of the bootstrap's blocks of frames [s] (default 10).
        n_bootstrap: bootstrap resamples (default 300).
        seed: of the bootstrap.

    Example::

        radius = InteractionRadius().compute(tracks)
        radius.result.interaction_radius, radius.result.interval
    """

    def __init__(self, *, max_radius: float = 2.0, bin_width: float = 0.005,
                 smoothing: float = 0.01, block: float = 10.0, n_bootstrap: int = 300,
                 seed: int = 0) -> None:
        if not (max_radius > 0 and 0 < bin_width < max_radius and smoothing >= 0
                and block > 0):
            raise ValueError("max_radius, bin_width and block must be positive (bin_width "
                             "below max_radius) and smoothing >= 0")
        self.max_radius = float(max_radius)
        self.bin_width = float(bin_width)
        self.smoothing = float(smoothing)
        self.block = float(block)
        self.n_bootstrap = int(n_bootstrap)
        self.seed = int(seed)

    def compute(self, tracks: Tracks) -> InteractionRadius:
        """Fits R_i to ``tracks`` (calibrated to metres, with a frame rate)."""
        if tracks.units != "m":
            raise ValueError(f"{tracks.source}: the interaction radius needs positions in "
                             f"metres, got {tracks.units!r}; calibrate the tracks first")
        if tracks.fps is None or not tracks.fps > 0:
            raise ValueError(f"{tracks.source}: the interaction radius needs the frame rate "
                             "(fps) for its blocks of frames")
        finite = np.isfinite(tracks.positions).all(axis=-1)
        if not finite.any():
            raise ValueError(f"{tracks.source}: the interaction radius: every position is NaN")
        if finite.sum(axis=1).max() < 2:
            raise ValueError(f"{tracks.source}: the interaction radius needs frames with at "
                             "least two animals")
        edges = np.arange(0.0, self.max_radius + self.bin_width / 2, self.bin_width)
        radii = 0.5 * (edges[1:] + edges[:-1])
        counts = np.zeros((tracks.n_frames, radii.size))
        used = 0
        for k in range(tracks.n_frames):
            p = tracks.positions[k][finite[k]]
            if p.shape[0] < 2:
                continue
            used += 1
            pairs = cKDTree(p).query_pairs(self.max_radius, output_type="ndarray")
            if pairs.size:
                d = np.hypot(*(p[pairs[:, 0]] - p[pairs[:, 1]]).T)
                counts[k] = np.histogram(d, edges)[0]
        per_block = max(1, round(self.block * float(tracks.fps)))
        n_blocks = math.ceil(tracks.n_frames / per_block)
        blocks = np.add.reduceat(counts, np.arange(0, tracks.n_frames, per_block), axis=0)
        n_pairs = int(counts.sum())
        g, peak, height, hole, radius = self._fit(radii, blocks.sum(axis=0))
        reason = ""
        if n_pairs < MIN_PAIRS:
            reason = f"only {n_pairs} pairs closer than {self.max_radius} m (need {MIN_PAIRS})"
        elif not (hole < HOLE_LEVEL and height > PEAK_LEVEL and math.isfinite(radius)):
            reason = (f"no contact peak in g(r): hole level {hole:.3g} (needs < {HOLE_LEVEL}),"
                      f" peak {height:.3g} (needs > {PEAK_LEVEL}); the animals show no "
                      "short-range repulsion within max_radius")
        identified = not reason
        sigma = position_noise(tracks)
        resolution = math.hypot(math.sqrt(2.0) * sigma if math.isfinite(sigma) else 0.0,
                                self.smoothing)
        interval = (math.nan, math.nan)
        if identified:
            rng = np.random.default_rng(self.seed)
            boot = np.array([self._fit(radii, blocks[rng.integers(0, n_blocks, n_blocks)]
                                       .sum(axis=0))[4] for _ in range(self.n_bootstrap)])
            lo, hi = percentile_interval(boot)
            interval = (lo - resolution, hi + resolution)
        else:
            radius = math.nan
        self._result = ContactEstimate(
            interaction_radius=radius, interval=interval, identified=identified,
            peak_radius=peak, peak_height=height, hole_level=hole, radii=radii,
            pair_correlation=g, n_frames=used, n_pairs=n_pairs, n_blocks=n_blocks,
            resolution=resolution, reason=reason)
        return self

    def _fit(self, radii: np.ndarray, counts: np.ndarray) -> tuple:
        """(g, peak radius, peak height, hole level, R_i) from pair counts per bin."""
        g = counts / (2 * math.pi * radii * self.bin_width)
        far = g[radii > self.max_radius / 2].mean()
        if not far > 0:
            return g, math.nan, math.nan, math.nan, math.nan
        g = g / far
        if self.smoothing > 0:
            g = ndimage.gaussian_filter1d(g, self.smoothing / self.bin_width, mode="nearest")
        inner = radii <= self.max_radius / 2
        k_peak = int(np.argmax(np.where(inner, g, -np.inf)))
        peak, height = float(radii[k_peak]), float(g[k_peak])
        hole_sel = radii < peak / 2
        hole = float(g[hole_sel].mean()) if hole_sel.any() else math.nan
        slope = np.gradient(g, self.bin_width)
        # The fall beyond the peak: up to the first bin where g stops falling.
        stop = k_peak + 1
        while stop < radii.size - 1 and slope[stop] < 0:
            stop += 1
        if stop <= k_peak + 1:
            return g, peak, height, hole, math.nan
        k = k_peak + 1 + int(np.argmin(slope[k_peak + 1:stop]))
        radius = float(radii[k])
        if 0 < k < radii.size - 1:
            y0, y1, y2 = slope[k - 1], slope[k], slope[k + 1]
            denom = y0 - 2 * y1 + y2
            if denom > 0:
                radius += 0.5 * (y0 - y2) / denom * self.bin_width
        return g, peak, height, hole, radius
