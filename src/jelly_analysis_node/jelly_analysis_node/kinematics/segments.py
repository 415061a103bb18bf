"""Per-animal track segments for the kinematic estimators, and how much data they used.

A segment is a run of one id's frames in which the animal is followed without doubt: it
starts at an observation and ends at the last observation before a gap longer than
``max_gap_frames`` missing frames, before a suspected id switch (the tracking QA's rule,
``tracking.tracks.suspected_switches``, with its threshold ``jump_factor * median one-frame
step`` recomputed in the table's own units) or at the end of the recording. Shorter gaps stay
inside a segment as NaN rows (a state-space filter predicts across them). Segments with fewer
than ``min_observations`` observed frames are dropped but counted in the `DataUsed` summary;
no animal is dropped without a count.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from jelly_analysis_node.tracking.tracks import (
    DEFAULT_JUMP_FACTOR,
    Tracks,
    consecutive_steps,
    median_step,
    suspected_switches,
)

CONFIDENCE = 0.95  # of every interval the estimators report


@dataclass(frozen=True)
class Segment:
    """One animal's frames ``start`` .. ``stop - 1`` (frame indices of the table).

    ``positions`` (stop - start, 2) [table units], NaN rows are bridged gaps; the first and
    last rows are observed."""

    animal: int  # index into Tracks.ids
    start: int
    stop: int
    positions: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.stop - self.start

    @property
    def n_observed(self) -> int:
        return int(np.isfinite(self.positions[:, 0]).sum())


@dataclass(frozen=True)
class DataUsed:
    """How much of a recording an estimate used (counts of observed frames, not slots)."""

    animals: int  # animals with at least one segment used
    animals_in_table: int
    animals_without_segment: tuple[int, ...]  # ids with no segment long enough
    segments: int  # used
    segments_too_short: int  # dropped, with their observed frames below
    observed_frames: int  # observed (frame, id) points inside used segments
    observed_frames_too_short: int
    observed_frames_in_table: int
    bridged_missing_frames: int  # missing frames inside used segments (gaps bridged)
    splits_at_gaps: int  # gaps longer than max_gap_frames
    splits_at_switches: int  # suspected id switches
    seconds: float  # observed frames used / fps

    def summary(self) -> dict[str, int | float]:
        """Flat counts (for logs and reports)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["animals_without_segment"] = len(self.animals_without_segment)
        return out


def split_segments(tracks: Tracks, *, min_observations: int = 10, max_gap_frames: int = 10,
                   jump_factor: float = DEFAULT_JUMP_FACTOR, require: bool = True
                   ) -> tuple[list[Segment], DataUsed]:
    """The segments of ``tracks`` with at least ``min_observations`` observed frames, in
    (animal, start) order, and the `DataUsed` summary.

    Raises ValueError, naming the problem, if the table has no frame rate, no finite
    position, or (with ``require``) no segment long enough; without ``require`` no segment
    is an empty list, for estimators that report "not identified" instead."""
    if tracks.fps is None or not math.isfinite(tracks.fps) or tracks.fps <= 0:
        raise ValueError(f"{tracks.source}: the frame rate is unknown (load the tracks with "
                         "fps=): the kinematics need the frame interval")
    pos = np.asarray(tracks.positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"{tracks.source}: positions must be (n_frames, n_ids, 2), "
                         f"got {pos.shape}")
    observed = np.isfinite(pos).all(axis=2)
    if not observed.any():
        raise ValueError(f"{tracks.source}: no finite positions in {pos.shape[0]} frames x "
                         f"{pos.shape[1]} ids")
    k, i, elapsed, step = consecutive_steps(tracks.frames, pos)
    threshold = jump_factor * median_step(elapsed, step)
    switch = (suspected_switches(elapsed, step, threshold) if math.isfinite(threshold)
              else np.zeros(k.shape, bool))
    long_gap = elapsed - 1 > max_gap_frames
    split_after = np.zeros(pos.shape[:2], bool)  # a segment starts at (k, i)
    split_after[k[switch | long_gap], i[switch | long_gap]] = True

    used: list[Segment] = []
    short, short_frames = 0, 0
    for a in range(pos.shape[1]):
        rows = np.nonzero(observed[:, a])[0]
        if rows.size == 0:
            continue
        starts = [0, *np.nonzero(split_after[rows, a])[0].tolist(), rows.size]
        for s0, s1 in itertools.pairwise(starts):
            first, last = rows[s0], rows[s1 - 1]
            if s1 - s0 < min_observations:
                short += 1
                short_frames += s1 - s0
                continue
            seg_pos = np.where(observed[first:last + 1, a, None], pos[first:last + 1, a],
                               np.nan)
            used.append(Segment(a, int(first), int(last + 1), seg_pos))
    with_segment = {s.animal for s in used}
    observed_used = sum(s.n_observed for s in used)
    data = DataUsed(
        animals=len(with_segment), animals_in_table=int(pos.shape[1]),
        animals_without_segment=tuple(int(tracks.ids[a]) for a in range(pos.shape[1])
                                      if a not in with_segment),
        segments=len(used), segments_too_short=short, observed_frames=observed_used,
        observed_frames_too_short=short_frames,
        observed_frames_in_table=int(observed.sum()),
        bridged_missing_frames=sum(s.n_frames - s.n_observed for s in used),
        splits_at_gaps=int(long_gap.sum()), splits_at_switches=int(switch.sum()),
        seconds=observed_used / float(tracks.fps))
    if not used and require:
        longest = int(np.max(observed.sum(axis=0)))
        raise ValueError(f"{tracks.source}: no segment of at least {min_observations} observed "
                         f"frames ({pos.shape[1]} ids, {short} shorter segments, the longest "
                         f"id has {longest} observed frames)")
    return used, data


def position_noise(tracks: Tracks) -> float:
    """sigma of white position noise from the second differences x_{k+1} - 2 x_k + x_{k-1}
    (variance 6 sigma^2 per coordinate when the motion's own curvature is small), by the
    median absolute deviation [m]."""
    second = np.diff(tracks.positions, n=2, axis=0).reshape(-1)
    second = second[np.isfinite(second)]
    if second.size == 0:
        return math.nan
    return float(1.4826 * np.median(np.abs(second - np.median(second))) / math.sqrt(6.0))


def check_tracks(tracks: Tracks, what: str, min_frames: int) -> None:
    """ValueError naming the problem when the recording cannot carry an estimate."""
    if tracks.fps is None or not (tracks.fps > 0):
        raise ValueError(f"{tracks.source}: {what} needs the frame rate (fps); pass fps= when "
                         "loading the tracks")
    if tracks.units != "m":
        raise ValueError(f"{tracks.source}: {what} needs positions in metres, got "
                         f"{tracks.units!r}; calibrate the tracks first")
    finite = np.isfinite(tracks.positions).all(axis=-1)
    if not finite.any():
        raise ValueError(f"{tracks.source}: {what}: every position is NaN")
    if finite.sum(axis=0).max() < min_frames:
        raise ValueError(f"{tracks.source}: {what} needs animals tracked over at least "
                         f"{min_frames} frames; the longest track has "
                         f"{int(finite.sum(axis=0).max())}")


def percentile_interval(values: np.ndarray) -> tuple[float, float]:
    """The central CONFIDENCE interval of bootstrap replicates (NaN ones left out)."""
    values = values[np.isfinite(values)]
    if values.size == 0:
        return (math.nan, math.nan)
    a = (1.0 - CONFIDENCE) / 2.0
    return (float(np.quantile(values, a)), float(np.quantile(values, 1.0 - a)))


def heading_window_segments(tracks: Tracks, what: str, heading_window: float, max_gap: float,
                            windows: int, extra_frames: int
                            ) -> tuple[float, int, list[Segment]]:
    """The frame interval dt [s], half of ``heading_window`` [s] in frames, and the segments
    (gaps up to ``max_gap`` s bridged) with at least ``windows`` half windows plus
    ``extra_frames`` observed frames, for estimators that take headings over a window.
    ValueError naming ``what`` when the recording cannot carry it (`check_tracks`)."""
    dt = 1.0 / float(tracks.fps) if tracks.fps else math.nan
    half = max(1, round(heading_window / 2.0 / dt)) if math.isfinite(dt) else 1
    min_frames = windows * half + extra_frames
    check_tracks(tracks, what, min_frames)
    segments = split_segments(tracks, min_observations=min_frames,
                              max_gap_frames=max(0, round(max_gap / dt)), require=False)[0]
    return dt, half, segments


class Estimator:
    """The estimators' shape (freud's): settings in the constructor, ``compute(tracks)`` fits
    and returns the estimator, ``result`` is the last fit."""

    _result = None

    @property
    def result(self):
        if self._result is None:
            raise RuntimeError(f"{type(self).__name__}: call compute(tracks) first")
        return self._result
