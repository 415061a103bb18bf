"""Readers for real animal-tracking outputs, a common ``Tracks`` table, a QA report, and the
calibration from tracker units to tank metres. ROS-free (numpy, PyYAML; h5py for SLEAP).

Formats (``load_tracks(source, format=None)`` detects them; ``format=`` overrides):

- ``trex``: TRex per-individual ``.npz`` files of one recording (a folder, a glob, a list of
  files or one file). The identity is the number at the end of the file name
  (``<video>_fish12.npz``); sidecars without one (``_statistics.npz``, ``_memory.npz``) are
  skipped in folders and globs. Position keys: ``position="auto"`` takes the first of
  ``X#wcentroid``/``Y#wcentroid``, ``X``/``Y`` (head), ``X#pcentroid``, ``X#centroid`` that
  exists and has a finite value; ``inf`` (TRex's "missing") becomes NaN and is counted. Time
  is the files' ``time`` key [s]; the frame rate is 1 / median time step.
- ``idtracker``: idtracker.ai ``trajectories.npy`` (0-d object array wrapping a dict with
  ``trajectories[frame, id, xy]``, ``frames_per_second``, ``body_length``, ``setup_points``)
  or a plain (frames, ids, 2) array. The pickle is read with a restricted unpickler that
  only builds numpy arrays, dicts, numbers and strings, so a hostile file cannot run code.
  Ids are the 0-based columns (idtracker.ai's GUI counts from 1).
- ``fasttrack``: FastTrack ``tracking.txt`` (tab-separated, header, one row per detection);
  ``part="body"`` (default), ``"head"`` or ``"tail"`` picks xBody/yBody, xHead/... .
- ``sleap``: SLEAP analysis HDF5, ``tracks[track, xy, node, frame]``. ``node="centroid"``
  (default) is the mean of the nodes present in that frame (NaN only when all are missing;
  it jitters by a fraction of a body length when extremities drop out); ``node="thorax"``
  or an index takes one node. Frames with ``track_occupancy == 0`` are missing.
- ``csv``: plain ``frame,id,x,y`` (comma, tab, semicolon or whitespace; optional header whose
  names may be e.g. frame/id/x/y, track_id, pos_x ...; extra columns are ignored).
- ``mot``: MOTChallenge-style ``frame,id,bb_left,bb_top,bb_width,bb_height,conf,...``; the
  position is the box centre. ``id == -1`` rows (untracked detections) and rows with
  ``conf < min_conf`` (if given) are counted as ignored.

Frame axis: all frames from the first to the last seen, so gaps are explicit NaN rows.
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
import glob as _glob
import math
import pickle
import re
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

__all__ = [
    "FORMATS",
    "Calibration",
    "CalibrationError",
    "QAReport",
    "RowIssue",
    "TrackingFileError",
    "Tracks",
    "count_outside",
    "detect_format",
    "load_tracks",
    "read_csv",
    "read_fasttrack",
    "read_idtracker",
    "read_mot",
    "read_sleap",
    "read_trex",
]

FORMATS = ("trex", "idtracker", "fasttrack", "sleap", "csv", "mot")
DEFAULT_JUMP_FACTOR = 10.0
MAX_EXAMPLES = 50  # per QA category; the counts are always complete
_MAX_TABLE_BYTES = 4 << 30


# ---------------------------------------------------------------- errors and QA


class TrackingFileError(ValueError):
    """A tracking file that cannot be read; names the file and, if known, line and field."""

    def __init__(self, path: Any, message: str, *, line: int | None = None,
                 field: str | None = None) -> None:
        self.path, self.line, self.field, self.reason = str(path), line, field, message
        where = self.path + (f":{line}" if line is not None else "")
        super().__init__(f"{where}: " + (f"field {field!r}: " if field else "") + message)


class CalibrationError(ValueError):
    """An invalid calibration; names the file (if any) and the key."""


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


def _add(examples: list, items: Sequence) -> None:
    room = MAX_EXAMPLES - len(examples)
    if room > 0:
        examples.extend(items[:room])


# ---------------------------------------------------------------- the common table


@dataclass
class Tracks:
    """Positions of ``n_ids`` animals over ``n_frames`` consecutive frames.

    ``positions[k, i]`` is (x, y) of ``ids[i]`` at ``frames[k]`` (float64, NaN = missing), in
    ``units`` (file units until calibrated, then "m"); ``time[k]`` in seconds (NaN if the frame
    rate is unknown)."""

    frames: np.ndarray  # (n_frames,) int64, consecutive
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
            n, ex = _outside(pos, size, self.frames, self.ids)
            qa.outside_tank = n + int(bad.sum())
            qa.outside_examples = ex
        qa.notes.append(f"calibrated from {self.units} to m ({calibration.kind}); "
                        f"median_step/jump_threshold stay in {self.units}")
        return replace(self, positions=pos, units="m", qa=qa, meta=dict(self.meta))


def _outside(pos: np.ndarray, size: float | Sequence[float], frames: np.ndarray,
             ids: np.ndarray) -> tuple[int, list[tuple[int, int]]]:
    sx, sy = (float(size), float(size)) if np.ndim(size) == 0 else map(float, size)
    x, y = pos[..., 0], pos[..., 1]
    out = np.isfinite(x) & ((x < 0) | (x > sx) | (y < 0) | (y > sy))
    k, i = np.nonzero(out)
    ex = [(int(frames[a]), int(ids[b])) for a, b in zip(k[:MAX_EXAMPLES], i[:MAX_EXAMPLES])]
    return int(out.sum()), ex


def count_outside(positions: Any, tank_size: float | Sequence[float]) -> int:
    """Number of finite points of a (..., 2) array outside [0, sx] x [0, sy]."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 1, 2)
    return _outside(p, tank_size, np.arange(p.shape[0]), np.zeros(1, np.int64))[0]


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


def _frame_axis(path: Any, frame_values: np.ndarray, n_ids: int) -> np.ndarray:
    if frame_values.size == 0:
        raise TrackingFileError(path, "no valid data rows")
    f0, f1 = int(frame_values.min()), int(frame_values.max())
    if (f1 - f0 + 1) * max(n_ids, 1) * 16 > _MAX_TABLE_BYTES:
        raise TrackingFileError(path, f"frames {f0}..{f1} x {n_ids} ids is too large a table; "
                                "is a frame number malformed?")
    return np.arange(f0, f1 + 1, dtype=np.int64)


def _finish(path: Any, fmt: str, frames: np.ndarray, ids: np.ndarray, positions: np.ndarray,
            time: np.ndarray, fps: float | None, units: str, qa: QAReport,
            meta: dict[str, Any], jump_factor: float,
            jump_threshold: float | None) -> Tracks:
    """Gaps, missing counts and the id-switch heuristic; builds the Tracks."""
    n_f, n_i = positions.shape[:2]
    qa.n_frames, qa.n_ids = n_f, n_i
    for ex in (qa.malformed_examples, qa.duplicate_examples, qa.ignored_examples):
        ex.sort(key=lambda e: (e.file, e.line))
    fin = np.isfinite(positions[..., 0])
    qa.observed_points = int(fin.sum())
    qa.missing_points = int(fin.size - qa.observed_points)
    if n_f and n_i:
        idx = np.where(fin, np.arange(n_f, dtype=np.int32)[:, None], np.int32(-1))
        last = np.maximum.accumulate(idx, axis=0)
        prev = np.vstack([np.full((1, n_i), -1, np.int32), last[:-1]])
        k_i, i_i = np.nonzero(fin & (prev >= 0))
        p_i = prev[k_i, i_i]
        elapsed = (frames[k_i] - frames[p_i]).astype(np.float64)
        step = np.hypot(*(positions[k_i, i_i] - positions[p_i, i_i]).T)
        gap = elapsed > 1
        qa.gaps = int(gap.sum())
        qa.max_gap_frames = int(elapsed[gap].max() - 1) if qa.gaps else 0
        one = step[(elapsed == 1) & (step > 0)]
        qa.median_step = float(np.median(one)) if one.size else math.nan
        thr = (float(jump_threshold) if jump_threshold is not None
               else jump_factor * qa.median_step)
        qa.jump_threshold = thr
        if math.isfinite(thr):
            flag = step > thr * elapsed
            qa.id_switches = int(flag.sum())
            sel = np.nonzero(flag)[0][:MAX_EXAMPLES]
            qa.id_switch_examples = [(int(frames[k_i[s]]), int(ids[i_i[s]]), float(step[s]),
                                      float(thr * elapsed[s])) for s in sel]
        else:
            qa.notes.append("no one-frame steps: id-switch heuristic not applied")
    if fps is None:
        qa.notes.append("no frame rate in the file: time is NaN (pass fps=)")
    return Tracks(frames=frames, time=time, ids=ids.astype(np.int64), positions=positions,
                  fps=fps, units=units, format=fmt, source=str(path), qa=qa, meta=meta)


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


def _table_from_rows(path: Any, fmt: str, frame: np.ndarray, ids: np.ndarray, xy: np.ndarray,
                     lines: np.ndarray, qa: QAReport, file_label: str) -> tuple:
    """(frames, ids, positions) from validated rows; counts duplicates (first kept)."""
    uid, col = np.unique(ids, return_inverse=True)
    frames = _frame_axis(path, frame, uid.size)
    row = frame - frames[0]
    key = row * uid.size + col
    _, first = np.unique(key, return_index=True)
    dup = np.ones(key.size, bool)
    dup[first] = False
    if dup.any():
        d = np.nonzero(dup)[0]
        qa.duplicate_rows += int(d.size)
        _add(qa.duplicate_examples, [RowIssue(file_label, int(lines[j]),
                                              f"duplicate of frame {int(frame[j])} id "
                                              f"{int(ids[j])} (first kept)")
                                     for j in d[:MAX_EXAMPLES]])
    pos = np.full((frames.size, uid.size, 2), np.nan)
    pos[row[first], col[first]] = xy[first]
    return frames, uid, pos


# ---------------------------------------------------------------- text formats

_CSV_ALIASES = {
    "frame": ("frame", "frames", "frame_idx", "frame_index", "frame_number", "frameno",
              "frame_id", "image", "imagenumber", "t"),
    "id": ("id", "track", "track_id", "trackid", "identity", "individual", "object_id", "tid"),
    "x": ("x", "pos_x", "x_pos", "xpos", "position_x", "centroid_x", "cx", "x_m", "x_px"),
    "y": ("y", "pos_y", "y_pos", "ypos", "position_y", "centroid_y", "cy", "y_m", "y_px"),
}
_MOT_ALIASES = {
    "frame": _CSV_ALIASES["frame"], "id": _CSV_ALIASES["id"],
    "left": ("bb_left", "bbleft", "left", "bbox_left", "x"),
    "top": ("bb_top", "bbtop", "top", "bbox_top", "y"),
    "w": ("bb_width", "bbwidth", "width", "w", "bbox_width"),
    "h": ("bb_height", "bbheight", "height", "h", "bbox_height"),
    "conf": ("conf", "confidence", "score"),
}
_MOT_POSITIONS = {"frame": 0, "id": 1, "left": 2, "top": 3, "w": 4, "h": 5, "conf": 6}
_FASTTRACK_PARTS = {"body": ("xBody", "yBody"), "head": ("xHead", "yHead"),
                    "tail": ("xTail", "yTail")}


def _content_lines(path: Path) -> list[tuple[int, str]]:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise TrackingFileError(path, f"cannot read: {e.strerror or e}") from None
    if not raw.strip():
        raise TrackingFileError(path, "empty file")
    if b"\x00" in raw[:4096]:
        raise TrackingFileError(path, "binary data in a text tracking file")
    text = raw.decode("utf-8-sig", errors="replace")
    return [(n, ln) for n, ln in enumerate(text.splitlines(), 1)
            if ln.strip() and not ln.lstrip().startswith("#")]


def _sniff_delimiter(line: str) -> str | None:
    for d in ("\t", ",", ";"):
        if d in line:
            return d
    return None  # whitespace


def _split(line: str, delim: str | None) -> list[str]:
    toks = line.split(delim) if delim is not None else line.split()
    return [t.strip().strip('"').strip("'") for t in toks]


def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _sniff_text(path: Path) -> tuple[list[tuple[int, str]], str | None, list[str] | None]:
    lines = _content_lines(path)
    if not lines:
        raise TrackingFileError(path, "no data rows (only comments or blank lines)")
    delim = _sniff_delimiter(lines[0][1])
    toks = _split(lines[0][1], delim)
    header = toks if not all(_is_number(t) for t in toks) else None
    return lines, delim, header


def _parse_rows(path: Path, lines: list[tuple[int, str]], delim: str | None,
                columns: dict[str, int], n_fields: int, qa: QAReport
                ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Float columns of the rows that parse; the others are counted as malformed."""
    names = list(columns)
    idx = [columns[n] for n in names]
    texts = [t for _, t in lines]
    nums = np.array([n for n, _ in lines], dtype=np.int64)
    vals = None
    if texts:
        try:
            arr = np.loadtxt(texts, delimiter=delim, dtype=np.float64, ndmin=2, comments=None,
                             quotechar='"')
            if arr.shape == (len(texts), n_fields):
                vals = arr[:, idx]
        except ValueError:
            vals = None
    if vals is None:  # slow path: find and count the bad rows
        good_vals, good_lines, bad = [], [], []
        for n, t in lines:
            toks = _split(t, delim)
            if len(toks) != n_fields:
                bad.append(RowIssue(path.name, n, f"expected {n_fields} fields, got {len(toks)}"))
                continue
            try:
                good_vals.append([float(toks[i]) for i in idx])
                good_lines.append(n)
            except ValueError:
                j = next(j for j, i in enumerate(idx) if not _is_number(toks[i]))
                bad.append(RowIssue(path.name, n, f"field {names[j]!r} is not a number: "
                                                  f"{toks[idx[j]]!r}"))
        qa.malformed_rows += len(bad)
        _add(qa.malformed_examples, bad)
        vals = np.array(good_vals, dtype=np.float64).reshape(-1, len(idx))
        nums = np.array(good_lines, dtype=np.int64)
    return {n: vals[:, j] for j, n in enumerate(names)}, nums


def _reject(mask: np.ndarray, cols: dict[str, np.ndarray], lines: np.ndarray,
            reason: Any, examples: list, file_label: str) -> tuple[dict, np.ndarray, int]:
    """Drop rows where ``mask``; returns (cols, lines, count) and records examples."""
    if not mask.any():
        return cols, lines, 0
    bad = np.nonzero(mask)[0]
    _add(examples, [RowIssue(file_label, int(lines[j]), reason(j)) for j in bad[:MAX_EXAMPLES]])
    keep = ~mask
    return {k: v[keep] for k, v in cols.items()}, lines[keep], int(bad.size)


def _integer_column(cols: dict, lines: np.ndarray, name: str, qa: QAReport, label: str,
                    allow_negative: bool) -> tuple[dict, np.ndarray]:
    v = cols[name]
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(v) | (v != np.round(v)) | (np.abs(v) > 2**53)
        if not allow_negative:
            bad |= v < 0
    kind = "an integer" if allow_negative else "a non-negative integer"
    cols, lines, n = _reject(bad, cols, lines, lambda j: f"field {name!r} must be {kind}, "
                             f"got {v[j]:g}", qa.malformed_examples, label)
    qa.malformed_rows += n
    return cols, lines


def _resolve_columns(path: Path, header: list[str], aliases: dict[str, tuple[str, ...]],
                     required: Sequence[str]) -> dict[str, int]:
    low = [h.strip().lower() for h in header]
    out = {}
    for role, names in aliases.items():
        hit = next((low.index(a) for a in names if a in low), None)
        if hit is None:
            if role in required:
                raise TrackingFileError(path, f"header has no column for {role!r} (looked for "
                                        f"{', '.join(names)}; header: {header})", line=1,
                                        field=role)
            continue
        out[role] = hit
    return out


def _read_text(path: Any, fmt: str, *, fps: float | None, part: str = "body",
               min_conf: float | None = None, jump_factor: float = DEFAULT_JUMP_FACTOR,
               jump_threshold: float | None = None) -> Tracks:
    path = Path(path)
    fps = _check_fps(fps, path)
    qa = QAReport(source=str(path), format=fmt)
    lines, delim, header = _sniff_text(path)
    label = path.name
    if header is not None:
        lines = lines[1:]
        n_fields = len(header)
        if fmt == "fasttrack":
            if part not in _FASTTRACK_PARTS:
                raise ValueError(f"part must be one of {list(_FASTTRACK_PARTS)}, got {part!r}")
            xk, yk = _FASTTRACK_PARTS[part]
            aliases = {"frame": ("imagenumber",), "id": ("id",), "x": (xk.lower(),),
                       "y": (yk.lower(),)}
            columns = _resolve_columns(path, header, aliases, aliases)
        elif fmt == "mot":
            columns = _resolve_columns(path, header, _MOT_ALIASES,
                                       ("frame", "id", "left", "top", "w", "h"))
        else:
            columns = _resolve_columns(path, header, _CSV_ALIASES, _CSV_ALIASES)
    else:
        if fmt == "fasttrack":
            raise TrackingFileError(path, "FastTrack tracking.txt needs its header line", line=1)
        n_fields = len(_split(lines[0][1], delim))
        if fmt == "mot":
            if n_fields < 6:
                raise TrackingFileError(path, f"MOT rows need >= 6 fields "
                                        "(frame,id,bb_left,bb_top,bb_width,bb_height), got "
                                        f"{n_fields}", line=lines[0][0])
            columns = {k: v for k, v in _MOT_POSITIONS.items() if v < n_fields}
        else:
            if n_fields < 4:
                raise TrackingFileError(path, f"rows need >= 4 fields (frame,id,x,y), got "
                                        f"{n_fields}", line=lines[0][0])
            columns = {"frame": 0, "id": 1, "x": 2, "y": 3}
    if not lines:
        raise TrackingFileError(path, "no data rows after the header")
    cols, nums = _parse_rows(path, lines, delim, columns, n_fields, qa)
    qa.rows = len(lines)
    cols, nums = _integer_column(cols, nums, "frame", qa, label, allow_negative=False)
    cols, nums = _integer_column(cols, nums, "id", qa, label, allow_negative=True)
    if fmt == "mot":
        cols, nums, n = _reject(cols["id"] == -1, cols, nums,
                                lambda j: "id -1 (untracked detection)", qa.ignored_examples,
                                label)
        qa.ignored_rows += n
        if min_conf is not None and "conf" in cols:
            c = cols["conf"]
            cols, nums, n = _reject(c < min_conf, cols, nums,
                                    lambda j: f"conf {c[j]:g} < min_conf {min_conf:g}",
                                    qa.ignored_examples, label)
            qa.ignored_rows += n
        with np.errstate(invalid="ignore"):
            neg = (cols["w"] < 0) | (cols["h"] < 0)
        w, h = cols["w"], cols["h"]
        cols, nums, n = _reject(neg, cols, nums, lambda j: f"negative box size {w[j]:g} x {h[j]:g}",
                                qa.malformed_examples, label)
        qa.malformed_rows += n
        xy = np.stack([cols["left"] + 0.5 * cols["w"], cols["top"] + 0.5 * cols["h"]], axis=1)
    else:
        xy = np.stack([cols["x"], cols["y"]], axis=1)
    ids = cols["id"].astype(np.int64)
    neg = ids < 0
    cols, nums, n = _reject(neg, cols, nums, lambda j: f"negative id {ids[j]}",
                            qa.malformed_examples, label)
    qa.malformed_rows += n
    xy, ids = xy[~neg], ids[~neg]
    if ids.size == 0:
        first = qa.malformed_examples[0] if qa.malformed_examples else None
        raise TrackingFileError(path, "no valid data rows" + (f" (first problem: {first.reason})"
                                                              if first else ""),
                                line=first.line if first else None)
    xy = _sanitize(xy, qa)
    frames, uid, pos = _table_from_rows(path, fmt, cols["frame"].astype(np.int64), ids, xy,
                                        nums, qa, label)
    units = "px" if fmt in ("fasttrack", "mot") else "file units"
    meta: dict[str, Any] = {"header": header, "delimiter": delim}
    if fmt == "fasttrack":
        meta["part"] = part
    return _finish(path, fmt, frames, uid, pos, _time_from_fps(frames, fps), fps, units, qa,
                   meta, jump_factor, jump_threshold)


def read_csv(path: Any, *, fps: float | None = None, jump_factor: float = DEFAULT_JUMP_FACTOR,
             jump_threshold: float | None = None) -> Tracks:
    """Plain ``frame,id,x,y`` text (see module doc)."""
    return _read_text(path, "csv", fps=fps, jump_factor=jump_factor,
                      jump_threshold=jump_threshold)


def read_mot(path: Any, *, fps: float | None = None, min_conf: float | None = None,
             jump_factor: float = DEFAULT_JUMP_FACTOR,
             jump_threshold: float | None = None) -> Tracks:
    """MOTChallenge-style text; position = bounding-box centre (see module doc)."""
    return _read_text(path, "mot", fps=fps, min_conf=min_conf, jump_factor=jump_factor,
                      jump_threshold=jump_threshold)


def read_fasttrack(path: Any, *, fps: float | None = None, part: str = "body",
                   jump_factor: float = DEFAULT_JUMP_FACTOR,
                   jump_threshold: float | None = None) -> Tracks:
    """FastTrack ``tracking.txt`` (px, image y down; no frame rate in the file)."""
    p = Path(path)
    if p.is_dir():
        p = p / "tracking.txt"
    return _read_text(p, "fasttrack", fps=fps, part=part, jump_factor=jump_factor,
                      jump_threshold=jump_threshold)


# ---------------------------------------------------------------- TRex

_TREX_ID = re.compile(r"^(?P<stem>.*?)_?(?P<prefix>[A-Za-z]*)(?P<num>\d+)\.npz$")
_TREX_POSITIONS = {"wcentroid": ("X#wcentroid", "Y#wcentroid"), "head": ("X", "Y"),
                   "pcentroid": ("X#pcentroid", "Y#pcentroid"),
                   "centroid": ("X#centroid", "Y#centroid")}


def _trex_files(source: Any) -> list[Path]:
    if isinstance(source, (list, tuple)):
        files = [Path(s) for s in source]
        explicit = True
    else:
        s = str(source)
        p = Path(s)
        if p.is_dir():
            files = sorted(p.glob("*.npz"))
            explicit = False
        elif any(c in s for c in "*?["):
            files = sorted(Path(f) for f in _glob.glob(s))
            explicit = False
        else:
            files = [p]
            explicit = True
    if not explicit:
        files = [f for f in files if _TREX_ID.match(f.name)]
    if not files:
        raise TrackingFileError(source, "no TRex per-individual .npz files found "
                                "(expected names ending in <number>.npz)")
    return files


def _npz_array(z: Any, path: Path, key: str) -> np.ndarray:
    try:
        return np.asarray(z[key])
    except KeyError:
        raise TrackingFileError(path, f"missing key (keys: {sorted(z.files)[:12]}...)",
                                field=key) from None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise TrackingFileError(path, f"cannot read array: {e}", field=key) from None


def read_trex(source: Any, *, fps: float | None = None, position: str = "auto",
              jump_factor: float = DEFAULT_JUMP_FACTOR,
              jump_threshold: float | None = None) -> Tracks:
    """TRex per-individual .npz files of one recording (see module doc)."""
    files = _trex_files(source)
    fps = _check_fps(fps, source)
    label_src = str(source) if not isinstance(source, (list, tuple)) else str(files[0].parent)
    qa = QAReport(source=label_src, format="trex")
    if position != "auto" and position not in _TREX_POSITIONS:
        raise ValueError(f"position must be 'auto' or one of {list(_TREX_POSITIONS)}, "
                         f"got {position!r}")
    opened = []
    stems: dict[str, Path] = {}
    seen: dict[int, Path] = {}
    for i, f in enumerate(files):
        m = _TREX_ID.match(f.name)
        if m:
            ident = int(m.group("num"))
            stems.setdefault(m.group("stem"), f)
        elif len(files) == 1:
            ident = 0
            qa.notes.append(f"{f.name}: no identity number in the name; using id 0")
        else:
            raise TrackingFileError(f, "cannot read the identity number from the file name")
        if ident in seen:
            raise TrackingFileError(f, f"identity {ident} also in {seen[ident].name}")
        seen[ident] = f
        try:
            z = np.load(f, allow_pickle=False)
        except FileNotFoundError:
            raise TrackingFileError(f, "no such file") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise TrackingFileError(f, f"not a readable .npz file: {e}") from None
        if not hasattr(z, "files"):
            raise TrackingFileError(f, "a single .npy array, not a TRex .npz")
        opened.append((ident, f, z))
    if len(stems) > 1:
        a, b = list(stems.values())[:2]
        raise TrackingFileError(b, f"files of different recordings ({a.name} vs {b.name})")
    if position == "auto":
        for cand, (kx, ky) in _TREX_POSITIONS.items():
            if all(kx in z.files and ky in z.files for _, _, z in opened) and any(
                    np.isfinite(_npz_array(z, f, kx)).any() for _, f, z in opened):
                position = cand
                break
        else:
            _, f, z = opened[0]
            raise TrackingFileError(f, "no position keys with finite values (looked for "
                                    f"{[k for k, _ in _TREX_POSITIONS.values()]})", field="X")
    kx, ky = _TREX_POSITIONS[position]
    per_file = []
    for ident, f, z in opened:
        fr = _npz_array(z, f, "frame")
        x, y = _npz_array(z, f, kx), _npz_array(z, f, ky)
        t = _npz_array(z, f, "time") if "time" in z.files else None
        miss = _npz_array(z, f, "missing") if "missing" in z.files else None
        for name, a in (("frame", fr), (kx, x), (ky, y), ("time", t), ("missing", miss)):
            if a is None:
                continue
            if a.ndim != 1 or a.shape != fr.shape:
                raise TrackingFileError(f, f"shape {a.shape}, expected ({fr.shape[0]},) like "
                                        "'frame'", field=name)
            if a.dtype.kind not in "fiub":
                raise TrackingFileError(f, f"dtype {a.dtype} is not numeric", field=name)
        qa.rows += fr.size
        with np.errstate(invalid="ignore"):
            frf = fr.astype(np.float64)
            bad = ~np.isfinite(frf) | (frf != np.round(frf)) | (frf < 0)
        if bad.any():
            b = np.nonzero(bad)[0]
            qa.malformed_rows += int(b.size)
            _add(qa.malformed_examples, [RowIssue(f.name, int(j), f"row {j}: frame {float(fr[j]):g} "
                                                  "is not a non-negative integer")
                                         for j in b[:MAX_EXAMPLES]])
        keep = ~bad
        xy = np.stack([x[keep], y[keep]], axis=1).astype(np.float64)
        if miss is not None:
            flagged = (miss[keep] != 0) & np.isfinite(xy).all(axis=1)
            if flagged.any():
                qa.notes.append(f"{f.name}: {int(flagged.sum())} rows flagged missing with "
                                "finite positions; kept as observed")
        per_file.append((ident, f, frf[keep].astype(np.int64), xy,
                         None if t is None else t[keep].astype(np.float64),
                         np.nonzero(keep)[0]))
    all_frames = np.concatenate([p[2] for p in per_file])
    order = np.argsort([p[0] for p in per_file])
    per_file = [per_file[i] for i in order]
    ids = np.array([p[0] for p in per_file], dtype=np.int64)
    frames = _frame_axis(label_src, all_frames, ids.size)
    pos = np.full((frames.size, ids.size, 2), np.nan)
    tt = np.full(frames.size, np.nan)
    for col, (ident, f, fr, xy, t, rows) in enumerate(per_file):
        xy = _sanitize(xy, qa)
        r = fr - frames[0]
        u, first = np.unique(r, return_index=True)
        if u.size != r.size:
            dup = np.setdiff1d(np.arange(r.size), first)
            qa.duplicate_rows += int(dup.size)
            _add(qa.duplicate_examples, [RowIssue(f.name, int(rows[j]), f"row {rows[j]}: "
                                                  f"duplicate frame {fr[j]} (first kept)")
                                         for j in dup[:MAX_EXAMPLES]])
        pos[u, col] = xy[first]
        if t is not None:
            tf = t[first]
            ok = np.isfinite(tf) & np.isnan(tt[u])
            tt[u[ok]] = tf[ok]
    meta: dict[str, Any] = {"position_keys": (kx, ky), "files": [str(p[1]) for p in per_file]}
    known = np.isfinite(tt)
    if fps is not None:
        time = _time_from_fps(frames, fps)
    elif known.sum() >= 2:
        kf, kt = frames[known].astype(np.float64), tt[known]
        dts = np.diff(kt) / np.diff(kf)
        dts = dts[np.isfinite(dts) & (dts > 0)]
        fps = float(1.0 / np.median(dts)) if dts.size else None
        time = tt.copy()
        if fps is not None and not known.all():
            time[~known] = np.interp(frames[~known], kf, kt)
            lo, hi = frames < kf[0], frames > kf[-1]
            time[lo] = kt[0] - (kf[0] - frames[lo]) / fps
            time[hi] = kt[-1] + (frames[hi] - kf[-1]) / fps
        if fps is not None:
            qa.notes.append(f"frame rate {fps:.4g} fps from the 'time' key (1/median step)")
    else:
        time = _time_from_fps(frames, None)
    return _finish(label_src, "trex", frames, ids, pos, time, fps, "trex_cm", qa, meta,
                   jump_factor, jump_threshold)


# ---------------------------------------------------------------- idtracker.ai

_SAFE_GLOBALS = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("numpy._core.numeric", "_frombuffer"), ("_codecs", "encode"),
    ("collections", "OrderedDict"), ("builtins", "set"), ("builtins", "frozenset"),
    ("builtins", "complex"),
}


class _ForbiddenGlobal(pickle.UnpicklingError):
    pass


class _SafeUnpickler(pickle.Unpickler):
    """Builds only numpy arrays/scalars/dtypes and plain containers; anything else raises."""

    def find_class(self, module: str, name: str) -> Any:
        mod = module.replace("numpy.core", "numpy._core", 1) if module.startswith(
            "numpy.core") else module
        mod = {"__builtin__": "builtins", "copy_reg": "copyreg"}.get(mod, mod)
        if (mod, name) not in _SAFE_GLOBALS:
            raise _ForbiddenGlobal(f"global '{module}.{name}' is not allowed")
        return super().find_class(mod, name)


def _load_npy(path: Path) -> Any:
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            _shape, _fortran, dtype = read_header(fh)
            if not dtype.hasobject:
                fh.seek(0)
                return np.load(fh, allow_pickle=False)
            obj = _SafeUnpickler(fh, encoding="latin1").load()
    except FileNotFoundError:
        raise TrackingFileError(path, "no such file") from None
    except _ForbiddenGlobal as e:
        raise TrackingFileError(path, f"refusing to unpickle: {e} (only numpy arrays, dicts, "
                                "numbers and strings are loaded)") from None
    except (pickle.UnpicklingError, ValueError, OSError, EOFError, TypeError, AttributeError,
            IndexError, KeyError, MemoryError) as e:
        raise TrackingFileError(path, f"not a readable .npy file: {e}") from None
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ():
        obj = obj.item()
    return obj


def read_idtracker(path: Any, *, fps: float | None = None,
                   jump_factor: float = DEFAULT_JUMP_FACTOR,
                   jump_threshold: float | None = None) -> Tracks:
    """idtracker.ai trajectories .npy (dict or plain array; see module doc)."""
    path = Path(path)
    if path.is_dir():
        for cand in ("trajectories/trajectories.npy", "trajectories.npy",
                     "trajectories/without_gaps.npy", "trajectories_wo_gaps.npy"):
            if (path / cand).exists():
                path = path / cand
                break
    obj = _load_npy(path)
    meta: dict[str, Any] = {}
    file_fps = None
    if isinstance(obj, dict):
        if "trajectories" not in obj:
            raise TrackingFileError(path, f"dict has no 'trajectories' (keys: {sorted(obj)})",
                                    field="trajectories")
        traj = obj["trajectories"]
        if obj.get("frames_per_second") is not None:
            file_fps = _check_fps(obj["frames_per_second"], path)
        for k in ("body_length", "setup_points", "video_path", "version", "length_unit",
                  "width", "height"):
            if k in obj:
                meta[k] = obj[k]
    elif isinstance(obj, np.ndarray):
        traj = obj
    else:
        raise TrackingFileError(path, f"holds a {type(obj).__name__}, expected a dict with "
                                "'trajectories' or a (frames, ids, 2) array")
    traj = np.asarray(traj)
    if traj.ndim != 3 or traj.shape[2] != 2 or traj.dtype.kind not in "fiu":
        raise TrackingFileError(path, f"shape {traj.shape} dtype {traj.dtype}, expected a "
                                "numeric (frames, ids, 2) array", field="trajectories")
    qa = QAReport(source=str(path), format="idtracker", rows=traj.shape[0] * traj.shape[1])
    pos = _sanitize(traj, qa)
    fps = _check_fps(fps, path) if fps is not None else file_fps
    frames = np.arange(traj.shape[0], dtype=np.int64)
    ids = np.arange(traj.shape[1], dtype=np.int64)
    if isinstance(obj, np.ndarray):
        qa.notes.append("plain array: no metadata (frame rate, body length)")
    return _finish(path, "idtracker", frames, ids, pos, _time_from_fps(frames, fps), fps, "px",
                   qa, meta, jump_factor, jump_threshold)


# ---------------------------------------------------------------- SLEAP


def read_sleap(path: Any, *, fps: float | None = None, node: str | int = "centroid",
               jump_factor: float = DEFAULT_JUMP_FACTOR,
               jump_threshold: float | None = None) -> Tracks:
    """SLEAP analysis HDF5 (see module doc for ``node``)."""
    try:
        import h5py
    except ImportError:  # pragma: no cover
        raise ImportError("reading SLEAP .h5 files needs h5py (pip install h5py)") from None
    path = Path(path)
    if not path.exists():
        raise TrackingFileError(path, "no such file")
    try:
        with h5py.File(path, "r") as h:
            if "tracks" not in h:
                raise TrackingFileError(path, f"no 'tracks' dataset (datasets: {list(h)}); not "
                                        "a SLEAP analysis file", field="tracks")
            tracks = np.asarray(h["tracks"][()])
            names = [n.decode() if isinstance(n, bytes) else str(n)
                     for n in h["node_names"][()]] if "node_names" in h else None
            tnames = [n.decode() if isinstance(n, bytes) else str(n)
                      for n in h["track_names"][()]] if "track_names" in h else None
            occ = np.asarray(h["track_occupancy"][()]) if "track_occupancy" in h else None
            attrs = dict(h.attrs)
    except TrackingFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise TrackingFileError(path, f"not a readable HDF5 file: {e}") from None
    if tracks.ndim != 4 or tracks.shape[1] != 2 or tracks.dtype.kind not in "fiu":
        raise TrackingFileError(path, f"shape {tracks.shape}, expected numeric (tracks, 2, "
                                "nodes, frames)", field="tracks")
    n_t, _, n_n, n_f = tracks.shape
    if names is not None and len(names) != n_n:
        raise TrackingFileError(path, f"{len(names)} node names for {n_n} nodes",
                                field="node_names")
    if occ is not None and occ.shape != (n_f, n_t):
        raise TrackingFileError(path, f"shape {occ.shape}, expected ({n_f}, {n_t})",
                                field="track_occupancy")
    data = tracks.transpose(3, 0, 2, 1).astype(np.float64)  # (frame, track, node, xy)
    qa = QAReport(source=str(path), format="sleap", rows=n_f * n_t)
    if isinstance(node, str) and node == "centroid":
        ok = np.isfinite(data).all(axis=-1)  # (frame, track, node): node fully present
        cnt = ok.sum(axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            pos = np.where(ok[..., None], data, 0.0).sum(axis=2) / cnt[..., None]
        none = cnt == 0
        pos[none] = np.nan
        with_inf = none & np.isinf(data).any(axis=(2, 3))
        qa.inf_to_nan += int(with_inf.sum())
        qa.nan_in_file += int((none & ~with_inf).sum())
        n_part = int((np.isfinite(data).any(axis=-1) & ~ok).sum())
        if n_part:
            qa.notes.append(f"{n_part} node points with one coordinate missing left out of "
                            "the centroid")
        used = "centroid of the nodes present"
    else:
        if isinstance(node, str):
            if names is None or node not in names:
                raise TrackingFileError(path, f"no node named {node!r} (nodes: {names})",
                                        field="node_names")
            j = names.index(node)
        else:
            j = int(node)
            if not 0 <= j < n_n:
                raise TrackingFileError(path, f"node index {j} out of range 0..{n_n - 1}")
        pos = _sanitize(data[:, :, j, :], qa)
        used = names[j] if names else f"node {j}"
    if occ is not None:
        unocc = (occ == 0) & np.isfinite(pos[..., 0])
        if unocc.any():
            qa.notes.append(f"{int(unocc.sum())} points in unoccupied track frames set to NaN")
            pos[unocc] = np.nan
    fps = _check_fps(fps, path)
    frames = np.arange(n_f, dtype=np.int64)
    meta = {"node": used, "node_names": names, "track_names": tnames, "attrs": attrs}
    return _finish(path, "sleap", frames, np.arange(n_t), pos, _time_from_fps(frames, fps),
                   fps, "px", qa, meta, jump_factor, jump_threshold)


# ---------------------------------------------------------------- detection and entry point

_TEXT_EXT = {".txt", ".csv", ".tsv", ".dat", ".mot"}
_H5_EXT = {".h5", ".hdf5", ".analysis.h5"}


def _detect_text(path: Path) -> str:
    lines, delim, header = _sniff_text(path)
    if header is not None:
        low = {h.strip().lower() for h in header}
        if {"xbody", "ybody", "imagenumber", "id"} <= low:
            return "fasttrack"
        if {"bb_left", "bb_top"} <= low:
            return "mot"
        if all(any(a in low for a in names) for names in _CSV_ALIASES.values()):
            return "csv"
        raise TrackingFileError(path, f"unknown header {header}: expected frame,id,x,y (csv), "
                                "MOT bb_left/bb_top/..., or FastTrack xBody/yBody/imageNumber",
                                line=lines[0][0])
    n = len(_split(lines[0][1], delim))
    if n in (4, 5):
        return "csv"
    if n >= 7:
        return "mot"
    raise TrackingFileError(path, f"cannot tell the format of headerless rows with {n} fields; "
                            "pass format='csv' or 'mot'", line=lines[0][0])


def detect_format(source: Any) -> str:
    """One of FORMATS, from the extension and contents; TrackingFileError if unclear."""
    if isinstance(source, (list, tuple)):
        return "trex"
    s = str(source)
    if any(c in s for c in "*?[") and not Path(s).exists():
        return "trex"
    p = Path(s)
    if p.is_dir():
        if any(_TREX_ID.match(f.name) for f in p.glob("*.npz")):
            return "trex"
        if (p / "tracking.txt").exists():
            return "fasttrack"
        if any((p / c).exists() for c in ("trajectories.npy", "trajectories/trajectories.npy",
                                          "trajectories_wo_gaps.npy")):
            return "idtracker"
        raise TrackingFileError(p, "folder with no TRex .npz, FastTrack tracking.txt or "
                                "idtracker.ai trajectories.npy")
    if not p.exists():
        raise TrackingFileError(p, "no such file")
    suf = p.suffix.lower()
    if suf == ".npz":
        return "trex"
    if suf == ".npy":
        return "idtracker"
    if suf in (".h5", ".hdf5"):
        return "sleap"
    if suf == ".slp":
        raise TrackingFileError(p, "a SLEAP project (.slp); export an analysis .h5 "
                                "(File > Export Analysis HDF5)")
    if suf in _TEXT_EXT or suf == "":
        return _detect_text(p)
    raise TrackingFileError(p, f"unknown extension {suf!r}; pass format= one of {FORMATS}")


_READERS = {"trex": read_trex, "idtracker": read_idtracker, "fasttrack": read_fasttrack,
            "sleap": read_sleap, "csv": read_csv, "mot": read_mot}


def load_tracks(source: Any, format: str | None = None, *, fps: float | None = None,
                calibration: Calibration | str | Path | None = None,
                tank_size: float | Sequence[float] | None = None,
                jump_factor: float = DEFAULT_JUMP_FACTOR, jump_threshold: float | None = None,
                **options: Any) -> Tracks:
    """Read any supported tracking output into ``Tracks``.

    ``format`` overrides detection. ``options`` go to the reader: ``position`` (trex),
    ``part`` (fasttrack), ``node`` (sleap), ``min_conf`` (mot). With ``calibration`` (a
    Calibration or a YAML path) the result is in tank metres and points outside the tank
    (``tank_size`` or the calibration's) are counted."""
    fmt = format or detect_format(source)
    if fmt not in _READERS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    tracks = _READERS[fmt](source, fps=fps, jump_factor=jump_factor,
                           jump_threshold=jump_threshold, **options)
    if calibration is not None:
        cal = (calibration if isinstance(calibration, Calibration)
               else Calibration.from_yaml(calibration))
        tracks = tracks.calibrated(cal, tank_size)
    elif tank_size is not None:
        tracks.qa.outside_tank, tracks.qa.outside_examples = _outside(
            tracks.positions, tank_size, tracks.frames, tracks.ids)
    return tracks


# ---------------------------------------------------------------- calibration

_CAL_KEYS = {"type", "scale", "offset", "flip_y", "homography", "tank_size", "units_in",
             "description"}


@dataclass(frozen=True, eq=False)
class Calibration:
    """Map from tracker coordinates (px, TRex units, ...) to tank metres.

    ``matrix`` is the 3x3 homogeneous map: (x_m, y_m, w) = matrix @ (u, v, 1), divided by w.
    ``kind`` is "scale_offset" (x_m = sx u + ox, y_m = +-sy v + oy, the sign negative with
    ``flip_y`` because image y points down) or "homography" (any plane-to-plane projection,
    e.g. fitted to four marked tank corners with ``from_correspondences``).

    YAML (``from_yaml``; unknown keys are errors)::

        type: scale_offset      # or: homography
        scale: 0.024            # m per input unit: a number or [sx, sy]
        offset: [0.0, 3.0]      # m, added after scaling (and flipping)
        flip_y: true            # y_tank = offset_y - sy * y
        # homography: [[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]]
        tank_size: 3.0          # optional: tank edge [m] (or [sx, sy]) for the outside count
        units_in: px            # optional, informative
        description: ...        # optional
    """

    matrix: np.ndarray
    kind: str = "scale_offset"
    tank_size: float | tuple[float, float] | None = None
    units_in: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        m = np.array(self.matrix, dtype=np.float64)
        if m.shape != (3, 3) or not np.isfinite(m).all():
            raise CalibrationError(f"calibration matrix must be a finite 3x3, got {m.shape}")
        if abs(np.linalg.det(m)) < 1e-300 or np.linalg.cond(m) > 1e15:
            raise CalibrationError("calibration matrix is singular")
        m.setflags(write=False)
        object.__setattr__(self, "matrix", m)

    # -- constructors
    @classmethod
    def identity(cls) -> Calibration:
        return cls(np.eye(3))

    @classmethod
    def scale_offset(cls, scale: float | Sequence[float], offset: Sequence[float] = (0.0, 0.0),
                     flip_y: bool = False, **kw: Any) -> Calibration:
        sx, sy = _pair(scale, "scale", positive=True)
        ox, oy = _pair(offset, "offset")
        return cls(np.array([[sx, 0.0, ox], [0.0, -sy if flip_y else sy, oy], [0, 0, 1.0]]),
                   "scale_offset", **kw)

    @classmethod
    def homography(cls, matrix: Any, **kw: Any) -> Calibration:
        m = _matrix(matrix)
        return cls(m / m[2, 2] if m[2, 2] != 0 else m, "homography", **kw)

    @classmethod
    def from_correspondences(cls, image_points: Any, tank_points: Any, **kw: Any) -> Calibration:
        """Least-squares homography (normalised DLT) from >= 4 point pairs."""
        src = np.asarray(image_points, dtype=np.float64)
        dst = np.asarray(tank_points, dtype=np.float64)
        if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or src.shape[0] < 4:
            raise CalibrationError(f"need >= 4 matching (x, y) pairs, got {src.shape} and "
                                   f"{dst.shape}")

        def norm(p: np.ndarray) -> np.ndarray:
            c = p.mean(axis=0)
            s = math.sqrt(2) / max(np.sqrt(((p - c) ** 2).sum(axis=1)).mean(), 1e-300)
            return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])

        ts, td = norm(src), norm(dst)
        hs = (ts @ np.c_[src, np.ones(len(src))].T).T
        hd = (td @ np.c_[dst, np.ones(len(dst))].T).T
        rows = []
        for (x, y, _), (u, v, _) in zip(hs, hd):
            rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
            rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
        _, sv, vt = np.linalg.svd(np.array(rows))
        if sv[-2] < 1e-12 * sv[0]:
            raise CalibrationError("degenerate point pairs (collinear?)")
        h = np.linalg.inv(td) @ vt[-1].reshape(3, 3) @ ts
        return cls.homography(h, **kw)

    @classmethod
    def fit_extent(cls, tracks: Tracks | Any, tank_size: float | Sequence[float],
                   margin: float = 0.0, flip_y: bool = True, **kw: Any) -> Calibration:
        """Uniform scale + offset that centres the finite positions' bounding box in the tank
        and fits it inside with ``margin`` metres to spare on every side. ``flip_y`` (default,
        image coordinates) turns image-down into tank-north."""
        if isinstance(tracks, Tracks):
            x0, x1, y0, y1 = tracks.extent()
        else:
            p = np.asarray(tracks, dtype=np.float64).reshape(-1, 2)
            p = p[np.isfinite(p).all(axis=1)]
            if p.size == 0:
                raise CalibrationError("no finite positions to fit")
            x0, x1, y0, y1 = p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()
        lx, ly = _pair(tank_size, "tank_size", positive=True)
        if not (0 <= margin and 2 * margin < min(lx, ly)):
            raise CalibrationError(f"margin {margin} must be >= 0 and < half the tank")
        wx, wy = x1 - x0, y1 - y0
        if max(wx, wy) <= 0:
            raise CalibrationError("the positions have zero extent")
        s = min((lx - 2 * margin) / wx if wx > 0 else math.inf,
                (ly - 2 * margin) / wy if wy > 0 else math.inf)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        sy = -s if flip_y else s
        kw.setdefault("tank_size", float(lx) if lx == ly else (float(lx), float(ly)))
        return cls(np.array([[s, 0, 0.5 * lx - s * cx], [0, sy, 0.5 * ly - sy * cy], [0, 0, 1]]),
                   "scale_offset", **kw)

    @classmethod
    def from_dict(cls, d: Any, source: str = "calibration") -> Calibration:
        if isinstance(d, dict) and set(d) == {"calibration"}:
            d = d["calibration"]
        if not isinstance(d, dict):
            raise CalibrationError(f"{source}: expected a mapping, got {type(d).__name__}")
        unknown = set(d) - _CAL_KEYS
        if unknown:
            raise CalibrationError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: "
                                   f"{sorted(_CAL_KEYS)}")
        kind = d.get("type", "homography" if "homography" in d else "scale_offset")
        extra: dict[str, Any] = {}
        try:
            if d.get("tank_size") is not None:
                ts = _pair(d["tank_size"], "tank_size", positive=True)
                extra["tank_size"] = ts[0] if np.ndim(d["tank_size"]) == 0 else ts
            extra["units_in"] = str(d.get("units_in", ""))
            extra["description"] = str(d.get("description", ""))
            if kind == "scale_offset":
                if "homography" in d:
                    raise CalibrationError("'homography' given with type scale_offset")
                if "scale" not in d:
                    raise CalibrationError("'scale' is required for type scale_offset")
                flip = d.get("flip_y", False)
                if not isinstance(flip, bool):
                    raise CalibrationError(f"'flip_y' must be true or false, got {flip!r}")
                return cls.scale_offset(d["scale"], d.get("offset", (0.0, 0.0)), flip, **extra)
            if kind == "homography":
                for k in ("scale", "offset", "flip_y"):
                    if k in d:
                        raise CalibrationError(f"{k!r} is not allowed with type homography "
                                               "(put it into the matrix)")
                if "homography" not in d:
                    raise CalibrationError("'homography' (3x3 list) is required")
                return cls.homography(d["homography"], **extra)
            raise CalibrationError(f"'type' must be scale_offset or homography, got {kind!r}")
        except CalibrationError as e:
            raise CalibrationError(f"{source}: {e}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> Calibration:
        p = Path(path)
        try:
            d = yaml.safe_load(p.read_text())
        except OSError as e:
            raise CalibrationError(f"{p}: cannot read: {e.strerror or e}") from None
        except yaml.YAMLError as e:
            raise CalibrationError(f"{p}: invalid YAML: {e}") from None
        return cls.from_dict(d, str(p))

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"type": self.kind}
        m = self.matrix
        if self.kind == "scale_offset":
            sx, sy = float(m[0, 0]), float(m[1, 1])
            d["scale"] = sx if sx == abs(sy) else [sx, abs(sy)]
            d["offset"] = [float(m[0, 2]), float(m[1, 2])]
            d["flip_y"] = bool(sy < 0)
        else:
            d["homography"] = m.tolist()
        if self.tank_size is not None:
            d["tank_size"] = (list(self.tank_size) if isinstance(self.tank_size, tuple)
                              else self.tank_size)
        if self.units_in:
            d["units_in"] = self.units_in
        if self.description:
            d["description"] = self.description
        return d

    def to_yaml(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    # -- use
    def apply(self, positions: Any) -> np.ndarray:
        """(..., 2) positions in tank metres (NaN stays NaN)."""
        p = np.asarray(positions, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"positions must have shape (..., 2), got {p.shape}")
        m = self.matrix
        x, y = p[..., 0], p[..., 1]
        out = np.empty_like(p)
        if self.kind == "scale_offset" or (m[2, 0] == 0 and m[2, 1] == 0):
            out[..., 0] = m[0, 0] * x + m[0, 1] * y + m[0, 2]
            out[..., 1] = m[1, 0] * x + m[1, 1] * y + m[1, 2]
            if m[2, 2] != 1:
                out /= m[2, 2]
            return out
        w = m[2, 0] * x + m[2, 1] * y + m[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            out[..., 0] = (m[0, 0] * x + m[0, 1] * y + m[0, 2]) / w
            out[..., 1] = (m[1, 0] * x + m[1, 1] * y + m[1, 2]) / w
        out[w <= 0] = np.inf  # behind the horizon: no tank point
        out[np.isnan(x) | np.isnan(y)] = np.nan
        return out


def _pair(v: Any, name: str, positive: bool = False) -> tuple[float, float]:
    if isinstance(v, bool) or v is None:
        raise CalibrationError(f"{name!r} must be a number or a pair of numbers, got {v!r}")
    vals = [v, v] if np.ndim(v) == 0 else list(v) if np.ndim(v) == 1 else None
    if vals is None or len(vals) != 2:
        raise CalibrationError(f"{name!r} must be a number or a pair of numbers, got {v!r}")
    out = []
    for a in vals:
        if isinstance(a, bool) or not isinstance(a, (int, float, np.integer, np.floating)):
            raise CalibrationError(f"{name!r} must be numeric, got {a!r}")
        a = float(a)
        if not math.isfinite(a) or (positive and a <= 0):
            raise CalibrationError(f"{name!r} must be {'positive and ' if positive else ''}"
                                   f"finite, got {v!r}")
        out.append(a)
    return out[0], out[1]


def _matrix(v: Any) -> np.ndarray:
    try:
        m = np.array(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"'homography' must be a 3x3 list of numbers, got {v!r}") from None
    if m.shape != (3, 3):
        raise CalibrationError(f"'homography' must be 3x3, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise CalibrationError("'homography' has non-finite entries")
    if abs(np.linalg.det(m)) < 1e-300 or np.linalg.cond(m) > 1e15:
        raise CalibrationError("'homography' is singular")
    return m
