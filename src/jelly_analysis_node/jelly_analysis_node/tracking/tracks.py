"""The common ``Tracks`` table every reader returns, its ``QAReport``, ``TrackingFileError``,
and the table-building steps the readers share (frame axis, point sanitising, duplicate rows,
frame rate and time, gaps and id switches, points outside the tank).

Frame axis: all frames from the first to the last seen, so gaps are explicit NaN rows. Size
limit: a reader never builds a table that needs more than ``MAX_TABLE_BYTES`` (2 GiB; about
48 bytes per (frame, id) slot with the QA's work arrays), judged from the sizes a file
*claims* before anything is allocated. Sparse frame numbers whose every-frame table would be
larger keep only the frames with data as rows (``frames`` is then increasing, not
consecutive, and each jump is a gap, noted in the QA); a table still too large is refused
with a ``TrackingFileError`` that says to read a part (fewer frames or ids).
Time: ``fps=`` (parameter) wins, then the file's frame rate/time; with neither, ``time`` is
NaN and ``fps`` None. Positions stay in the file's units until ``Tracks.calibrated``.

QA (``Tracks.qa``, a ``QAReport``): nothing is dropped silently. Counted are: NaN points in
the file, points with an ``inf`` coordinate (converted to NaN), points with one coordinate
missing (made fully NaN), missing (frame, id) slots and the gaps (runs of missing frames
between two observations of an id), malformed rows (with line numbers; a row that cannot be
parsed is skipped and counted, a file that cannot be read raises ``TrackingFileError``),
duplicate (frame, id) rows (the first is kept), ignored rows, suspected id switches and,
after calibration, points outside the tank. In text files a row is malformed if it has the
wrong number of fields or a field that is *used* (frame, id, x, y or the box) does not parse;
unused columns are not checked. ``partial_points`` is a sub-count of the NaN/inf points.

Id-switch heuristic (no tracker here records switches explicitly): for each id and each
pair of consecutive observations k frames apart, the step is a suspected switch if it is
longer than ``jump_factor * median_step * k``, where ``median_step`` is the median of all
non-zero one-frame steps of the recording (all ids) and ``jump_factor`` defaults to 10.
The bound grows linearly with k (a fish cannot outswim it across a gap, but a reassigned
identity usually lands far away). ``jump_threshold=`` sets the per-frame bound directly.
Each flagged step counts once; a swap A<->B and back counts as 4 (2 ids x 2 steps).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np

from jelly_analysis_node.tracking.calibration import Calibration

DEFAULT_JUMP_FACTOR = 10.0
MAX_EXAMPLES = 50  # per QA category; the counts are always complete
MAX_TABLE_BYTES = 2 << 30  # the largest frames x ids table a reader builds (module doc)
_BYTES_PER_SLOT = 48  # positions (16) and the work arrays of _finish (mask, indices, steps)
_ROW_CATEGORIES = ("malformed", "duplicate", "ignored")


# ---------------------------------------------------------------- errors and QA


class TrackingFileError(ValueError):
    """A tracking file that cannot be read; names the file and, if known, line and field."""

    def __init__(self, path: Any, message: str, *, line: int | None = None,
                 field: str | None = None) -> None:
        self.path, self.line, self.field, self.reason = str(path), line, field, message
        where = self.path + (f":{line}" if line is not None else "")
        super().__init__(f"{where}: " + (f"field {field!r}: " if field else "") + message)


class RowIssue(NamedTuple):
    """One counted problem: the file, the 1-based line (text files) or 0-based row index
    (array files, see ``reason``), and what was wrong."""

    file: str
    line: int
    reason: str


@dataclass
class QAReport:
    """Data-quality counts of one loaded recording (see module doc)."""

    source: str
    format: str
    n_frames: int = 0
    n_ids: int = 0
    rows: int = 0  # data rows (text) or stored samples (arrays) read
    observed_points: int = 0  # finite (frame, id) positions in the table
    missing_points: int = 0  # NaN (frame, id) slots in the table (any cause)
    gaps: int = 0  # runs of missing frames between two observations of an id
    max_gap_frames: int = 0
    nan_in_file: int = 0  # points stored as NaN in the file
    inf_to_nan: int = 0  # points with an inf coordinate, converted to NaN
    partial_points: int = 0  # one coordinate finite, the other not -> NaN
    malformed_rows: int = 0
    malformed_examples: list[RowIssue] = field(default_factory=list)
    duplicate_rows: int = 0
    duplicate_examples: list[RowIssue] = field(default_factory=list)
    ignored_rows: int = 0
    ignored_examples: list[RowIssue] = field(default_factory=list)
    id_switches: int = 0
    id_switch_examples: list[tuple[int, int, float, float]] = field(default_factory=list)
    median_step: float = math.nan  # per frame, file units
    jump_threshold: float = math.nan  # per frame, file units
    outside_tank: int | None = None  # None until checked against a tank
    outside_examples: list[tuple[int, int]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add_rows(self, category: str, count: int, examples: Sequence[RowIssue]) -> None:
        """Counts ``count`` rows as ``category`` ("malformed", "duplicate" or "ignored") and
        keeps the examples up to MAX_EXAMPLES of that category."""
        if category not in _ROW_CATEGORIES:
            raise ValueError(f"category must be one of {_ROW_CATEGORIES}, got {category!r}")
        setattr(self, f"{category}_rows", getattr(self, f"{category}_rows") + count)
        kept = getattr(self, f"{category}_examples")
        room = MAX_EXAMPLES - len(kept)
        if room > 0:
            kept.extend(examples[:room])

    def summary(self) -> dict[str, int | float | str]:
        """Flat counts (for /diagnostics KeyValues and logs)."""
        out: dict[str, int | float | str] = {
            "format": self.format, "source": self.source, "frames": self.n_frames,
            "ids": self.n_ids, "rows": self.rows, "observed_points": self.observed_points,
            "missing_points": self.missing_points, "gaps": self.gaps,
            "max_gap_frames": self.max_gap_frames, "nan_in_file": self.nan_in_file,
            "inf_to_nan": self.inf_to_nan, "partial_points": self.partial_points,
            "malformed_rows": self.malformed_rows, "duplicate_rows": self.duplicate_rows,
            "ignored_rows": self.ignored_rows, "id_switches": self.id_switches,
            "median_step": self.median_step, "jump_threshold": self.jump_threshold,
        }
        if self.outside_tank is not None:
            out["outside_tank"] = self.outside_tank
        return out

    @property
    def problems(self) -> int:
        """Rows/points that needed attention (not counting plain missing detections)."""
        return (self.inf_to_nan + self.partial_points + self.malformed_rows
                + self.duplicate_rows + self.id_switches + (self.outside_tank or 0))

    def __str__(self) -> str:
        lines = [f"{self.format} {self.source}: {self.n_frames} frames x {self.n_ids} ids"]
        lines += [f"  {k}: {v}" for k, v in self.summary().items()
                  if k not in ("format", "source", "frames", "ids")]
        for title, ex in (("malformed", self.malformed_examples),
                          ("duplicate", self.duplicate_examples),
                          ("ignored", self.ignored_examples)):
            lines += [f"  {title}: {e.file}:{e.line}: {e.reason}" for e in ex[:5]]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


# ---------------------------------------------------------------- the common table


@dataclass
class Tracks:
    """Positions of ``n_ids`` animals over ``n_frames`` consecutive frames.

    ``positions[k, i]`` is (x, y) of ``ids[i]`` at ``frames[k]`` (float64, NaN = missing), in
    ``units`` (file units until calibrated, then "m"); ``time[k]`` in seconds (NaN if the frame
    rate is unknown)."""

    frames: np.ndarray  # (n_frames,) int64, consecutive unless sparse (module doc)
    time: np.ndarray  # (n_frames,) float64 [s]
    ids: np.ndarray  # (n_ids,) int64
    positions: np.ndarray  # (n_frames, n_ids, 2) float64
    fps: float | None
    units: str
    format: str
    source: str
    qa: QAReport
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_ids(self) -> int:
        return int(self.ids.shape[0])

    def frame_points(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(ids, positions (m, 2)) of the animals observed at frame index ``k``."""
        p = self.positions[k]
        ok = np.isfinite(p[:, 0])
        return self.ids[ok], p[ok]

    def iter_frames(self) -> Iterator[tuple[int, float, np.ndarray, np.ndarray]]:
        """Yields (frame, time, ids, positions) of observed animals, frame by frame."""
        for k in range(self.n_frames):
            ids, p = self.frame_points(k)
            yield int(self.frames[k]), float(self.time[k]), ids, p

    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the finite positions."""
        p = self.positions.reshape(-1, 2)
        p = p[np.isfinite(p[:, 0])]
        if p.size == 0:
            raise ValueError(f"{self.source}: no finite positions")
        return (float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()),
                float(p[:, 1].max()))

    def calibrated(self, calibration: Calibration,
                   tank_size: float | Sequence[float] | None = None) -> Tracks:
        """A copy in tank metres; counts points outside [0, size]^2 if a tank size is given
        here or in the calibration (they are kept, not dropped)."""
        src = self.positions
        pos = calibration.apply(src)
        bad = np.isfinite(src[..., 0]) & ~np.isfinite(pos[..., 0])
        pos[bad] = np.nan
        qa = copy.deepcopy(self.qa)
        if bad.any():
            qa.notes.append(f"{int(bad.sum())} points map to infinity under the homography "
                            "(beyond its horizon); set to NaN and counted outside the tank")
        size = tank_size if tank_size is not None else calibration.tank_size
        if size is not None:
            _record_outside(qa, pos, size, self.frames, self.ids, also=int(bad.sum()))
        qa.notes.append(f"calibrated from {self.units} to m ({calibration.kind}); "
                        f"median_step/jump_threshold stay in {self.units}")
        return replace(self, positions=pos, units="m", qa=qa, meta=dict(self.meta))


# ---------------------------------------------------------------- points outside the tank


def _outside(pos: np.ndarray, size: float | Sequence[float], frames: np.ndarray,
             ids: np.ndarray) -> tuple[int, list[tuple[int, int]]]:
    sx, sy = (float(size), float(size)) if np.ndim(size) == 0 else map(float, size)
    x, y = pos[..., 0], pos[..., 1]
    out = np.isfinite(x) & ((x < 0) | (x > sx) | (y < 0) | (y > sy))
    k, i = np.nonzero(out)
    ex = [(int(frames[a]), int(ids[b])) for a, b in zip(k[:MAX_EXAMPLES], i[:MAX_EXAMPLES])]
    return int(out.sum()), ex


def _record_outside(qa: QAReport, pos: np.ndarray, size: float | Sequence[float],
                    frames: np.ndarray, ids: np.ndarray, also: int = 0) -> None:
    """Sets the QA outside-tank count (plus ``also`` points known to be outside) and examples."""
    n, qa.outside_examples = _outside(pos, size, frames, ids)
    qa.outside_tank = n + also


def count_outside(positions: Any, tank_size: float | Sequence[float]) -> int:
    """Number of finite points of a (..., 2) array outside [0, sx] x [0, sy]."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 1, 2)
    return _outside(p, tank_size, np.arange(p.shape[0]), np.zeros(1, np.int64))[0]


# ---------------------------------------------------------------- building the table


def _sanitize(xy: np.ndarray, qa: QAReport) -> np.ndarray:
    """NaN for every point that is not fully finite; counts NaN / inf / partial points."""
    xy = np.array(xy, dtype=np.float64, copy=True)
    fin = np.isfinite(xy)
    nan = np.isnan(xy)
    inf = np.isinf(xy)
    both_fin = fin.all(axis=-1)
    any_inf = inf.any(axis=-1)
    any_nan = nan.any(axis=-1)
    partial = fin.any(axis=-1) & ~both_fin
    qa.inf_to_nan += int(any_inf.sum())
    qa.nan_in_file += int((any_nan & ~any_inf).sum())
    qa.partial_points += int(partial.sum())
    xy[~both_fin] = np.nan
    return xy


def _not_integer(values: np.ndarray, allow_negative: bool = False) -> np.ndarray:
    """Mask of the values that are not (non-negative, unless allowed) whole numbers."""
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(values) | (values != np.round(values))
        if not allow_negative:
            bad |= values < 0
    return bad


def _check_table(path: Any, n_frames: int, n_ids: int, bytes_per_slot: int = _BYTES_PER_SLOT,
                 what: str = "") -> None:
    """Refuses a table of ``n_frames`` x ``n_ids`` slots of ``bytes_per_slot`` bytes beyond
    MAX_TABLE_BYTES; ``what`` names where the sizes come from."""
    need = int(n_frames) * max(int(n_ids), 1) * int(bytes_per_slot)
    if need > MAX_TABLE_BYTES:
        raise TrackingFileError(path, f"{what}{n_frames} frames x {n_ids} ids need about "
                                f"{need / 2**30:.3g} GiB to read, over the "
                                f"{MAX_TABLE_BYTES / 2**30:g} GiB limit (MAX_TABLE_BYTES); "
                                "read a part (a file with fewer frames or ids)")


def _npy_header(fh: Any) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from the header of the .npy data open in ``fh``, read before the data."""
    version = np.lib.format.read_magic(fh)
    read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
            else np.lib.format.read_array_header_2_0)
    shape, _fortran, dtype = read(fh)
    return shape, dtype


def _frame_axis(path: Any, frame_values: np.ndarray, n_ids: int) -> np.ndarray:
    """Every frame from the first to the last, or only the frames with data when that table
    would exceed MAX_TABLE_BYTES (module doc); the rows of ``frame_values`` are
    ``np.searchsorted(axis, frame_values)``."""
    if frame_values.size == 0:
        raise TrackingFileError(path, "no valid data rows")
    f0, f1 = int(frame_values.min()), int(frame_values.max())
    if (f1 - f0 + 1) * max(n_ids, 1) * _BYTES_PER_SLOT <= MAX_TABLE_BYTES:
        return np.arange(f0, f1 + 1, dtype=np.int64)
    frames = np.unique(frame_values).astype(np.int64)
    _check_table(path, frames.size, n_ids, what="the frames with data: ")
    return frames


def _first_rows(key: np.ndarray, qa: QAReport,
                issue: Callable[[int], RowIssue]) -> tuple[np.ndarray, np.ndarray]:
    """(the distinct keys, the index of each one's first row); every later row with a key
    already seen is counted as a duplicate, described by ``issue(row index)``."""
    unique, first = np.unique(key, return_index=True)
    if unique.size != key.size:
        dup = np.setdiff1d(np.arange(key.size), first)
        qa.add_rows("duplicate", int(dup.size), [issue(int(j)) for j in dup[:MAX_EXAMPLES]])
    return unique, first


def _table_from_rows(path: Any, frame: np.ndarray, ids: np.ndarray, xy: np.ndarray,
                     lines: np.ndarray, qa: QAReport, file_label: str) -> tuple:
    """(frames, ids, positions) from validated rows; counts duplicates (first kept)."""
    uid, col = np.unique(ids, return_inverse=True)
    frames = _frame_axis(path, frame, uid.size)
    row = np.searchsorted(frames, frame)
    _, first = _first_rows(row * uid.size + col, qa, lambda j: RowIssue(
        file_label, int(lines[j]), f"duplicate of frame {int(frame[j])} id {int(ids[j])} "
        "(first kept)"))
    pos = np.full((frames.size, uid.size, 2), np.nan)
    pos[row[first], col[first]] = xy[first]
    return frames, uid, pos


def consecutive_steps(frames: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every pair of consecutive observations of one id: (k, i, elapsed, step), each (m,):
    the later one's frame index ``k`` and id index ``i``, the frames between the two
    (1 = adjacent frames) and the step length between them. ``positions`` (n_frames,
    n_ids, 2), NaN = missing; ``frames`` (n_frames,)."""
    n_f, n_i = positions.shape[:2]
    fin = np.isfinite(positions[..., 0])
    idx = np.where(fin, np.arange(n_f, dtype=np.int32)[:, None], np.int32(-1))
    last = np.maximum.accumulate(idx, axis=0)
    prev = np.vstack([np.full((1, n_i), -1, np.int32), last[:-1]])
    k_i, i_i = np.nonzero(fin & (prev >= 0))
    p_i = prev[k_i, i_i]
    elapsed = (frames[k_i] - frames[p_i]).astype(np.float64)
    step = np.hypot(*(positions[k_i, i_i] - positions[p_i, i_i]).T)
    return k_i, i_i, elapsed, step


def median_step(elapsed: np.ndarray, step: np.ndarray) -> float:
    """The median of the non-zero one-frame steps (NaN if there are none)."""
    one = step[(elapsed == 1) & (step > 0)]
    return float(np.median(one)) if one.size else math.nan


def suspected_switches(elapsed: np.ndarray, step: np.ndarray,
                       threshold: float) -> np.ndarray:
    """The id-switch heuristic (module doc): a step longer than ``threshold`` per frame
    elapsed."""
    return step > threshold * elapsed


def _time_from_fps(frames: np.ndarray, fps: float | None) -> np.ndarray:
    if fps is None:
        return np.full(frames.shape, np.nan)
    return frames.astype(np.float64) / fps


def _check_fps(fps: Any, path: Any) -> float | None:
    if fps is None:
        return None
    try:
        f = float(fps)
    except (TypeError, ValueError):
        raise TrackingFileError(path, f"frame rate {fps!r} is not a number",
                                field="fps") from None
    if not (math.isfinite(f) and f > 0):
        raise TrackingFileError(path, f"frame rate must be > 0, got {fps!r}", field="fps")
    return f


def _finish(path: Any, fmt: str, frames: np.ndarray, ids: np.ndarray, positions: np.ndarray,
            time: np.ndarray | None, fps: float | None, units: str, qa: QAReport,
            meta: dict[str, Any], jump_factor: float,
            jump_threshold: float | None) -> Tracks:
    """Gaps, missing counts and the id-switch heuristic; builds the Tracks. ``time=None``
    means frame / fps."""
    if time is None:
        time = _time_from_fps(frames, fps)
    n_f, n_i = positions.shape[:2]
    qa.n_frames, qa.n_ids = n_f, n_i
    for ex in (qa.malformed_examples, qa.duplicate_examples, qa.ignored_examples):
        ex.sort(key=lambda e: (e.file, e.line))
    fin = np.isfinite(positions[..., 0])
    qa.observed_points = int(fin.sum())
    qa.missing_points = int(fin.size - qa.observed_points)
    if n_f and n_i:
        k_i, i_i, elapsed, step = consecutive_steps(frames, positions)
        gap = elapsed > 1
        qa.gaps = int(gap.sum())
        qa.max_gap_frames = int(elapsed[gap].max() - 1) if qa.gaps else 0
        qa.median_step = median_step(elapsed, step)
        thr = (float(jump_threshold) if jump_threshold is not None
               else jump_factor * qa.median_step)
        qa.jump_threshold = thr
        if math.isfinite(thr):
            flag = suspected_switches(elapsed, step, thr)
            qa.id_switches = int(flag.sum())
            sel = np.nonzero(flag)[0][:MAX_EXAMPLES]
            qa.id_switch_examples = [(int(frames[k_i[s]]), int(ids[i_i[s]]), float(step[s]),
                                      float(thr * elapsed[s])) for s in sel]
        else:
            qa.notes.append("no one-frame steps: id-switch heuristic not applied")
    if n_f > 1 and frames[-1] - frames[0] + 1 != n_f:
        qa.notes.append(f"sparse frames {int(frames[0])}..{int(frames[-1])}: only the {n_f} "
                        "frames with data are rows (every frame would exceed MAX_TABLE_BYTES); "
                        "the jumps between them are gaps")
    if fps is None:
        qa.notes.append("no frame rate in the file: time is NaN (pass fps=)")
    return Tracks(frames=frames, time=time, ids=ids.astype(np.int64), positions=positions,
                  fps=fps, units=units, format=fmt, source=str(path), qa=qa, meta=meta)


def _finish_dense(path: Any, fmt: str, positions: np.ndarray, fps: float | None, units: str,
                  qa: QAReport, meta: dict[str, Any], jump_factor: float,
                  jump_threshold: float | None) -> Tracks:
    """``_finish`` for a file that stores one (frame, id) grid: frames and ids are its
    0-based row and column numbers."""
    frames = np.arange(positions.shape[0], dtype=np.int64)
    ids = np.arange(positions.shape[1], dtype=np.int64)
    return _finish(path, fmt, frames, ids, positions, None, fps, units, qa, meta, jump_factor,
                   jump_threshold)


def tracks_from_frames(path: Any, fmt: str, stamps: Sequence[float],
                       frames: Sequence[tuple[np.ndarray, np.ndarray]], qa: QAReport, *,
                       fps: float | None = None, units: str = "m",
                       jump_factor: float = DEFAULT_JUMP_FACTOR,
                       jump_threshold: float | None = None) -> Tracks:
    """Tracks of a stream of frames (a message per frame, e.g. from a bag): frame k is
    ``frames[k] = (ids, positions (m, 2))`` at ``stamps[k]`` seconds. The frame rate is
    ``fps`` or, without it, one over the median interval between stamps; time is the stamps
    (frame / fps with ``fps``)."""
    n = len(frames)
    if n == 0:
        raise TrackingFileError(path, "no frames")
    counts = [len(ids) for ids, _ in frames]
    qa.rows = int(sum(counts))
    frame = np.repeat(np.arange(n, dtype=np.int64), counts)
    ids = np.concatenate([np.asarray(i, dtype=np.int64) for i, _ in frames])
    xy = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for _, p in frames])
    _check_table(path, n, np.unique(ids).size)
    rows, uid, pos = _table_from_rows(path, frame, ids, _sanitize(xy, qa),
                                      np.arange(frame.size), qa, str(path))
    stamps = np.asarray(stamps, dtype=np.float64)
    if fps is None:
        step = np.diff(stamps)
        step = step[step > 0]
        fps = float(1.0 / np.median(step)) if step.size else None
        time = stamps[rows]
    else:
        fps, time = _check_fps(fps, path), None
    return _finish(path, fmt, rows, uid, pos, time, fps, units, qa, {}, jump_factor,
                   jump_threshold)
