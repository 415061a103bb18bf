"""TRex per-individual ``.npz`` files of one recording (a folder, a glob, a list of files or
one file).

The identity is the number at the end of the file name (``<video>_fish12.npz``); sidecars
without one (``_statistics.npz``, ``_memory.npz``) are skipped in folders and globs. Position
keys: ``position="auto"`` takes the first of ``X#wcentroid``/``Y#wcentroid``, ``X``/``Y``
(head), ``X#pcentroid``, ``X#centroid`` that exists and has a finite value; ``inf`` (TRex's
"missing") becomes NaN and is counted. Time is the files' ``time`` key [s]; the frame rate is
1 / median time step.
"""

from __future__ import annotations

import glob as _glob
import math
import re
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from jelly_analysis_node.tracking.tracks import (
    DEFAULT_JUMP_FACTOR,
    MAX_EXAMPLES,
    QAReport,
    RowIssue,
    TrackingFileError,
    Tracks,
    _check_fps,
    _check_table,
    _finish,
    _first_rows,
    _frame_axis,
    _not_integer,
    _npy_header,
    _sanitize,
    _time_from_fps,
)

_TREX_ID = re.compile(r"^(?P<stem>.*?)_?(?P<prefix>[A-Za-z]*)(?P<num>\d+)\.npz$")
_TREX_POSITIONS = {"wcentroid": ("X#wcentroid", "Y#wcentroid"), "head": ("X", "Y"),
                   "pcentroid": ("X#pcentroid", "Y#pcentroid"),
                   "centroid": ("X#centroid", "Y#centroid")}


def is_identity_file(name: str) -> bool:
    """True for a file name of one TRex identity (``<video>_fish12.npz``), not a sidecar."""
    return _TREX_ID.match(name) is not None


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
        files = [f for f in files if is_identity_file(f.name)]
    if not files:
        raise TrackingFileError(source, "no TRex per-individual .npz files found "
                                "(expected names ending in <number>.npz)")
    return files


def _npz_array(z: Any, path: Path, key: str) -> np.ndarray:
    try:
        # a few KB of zip can inflate to GBs: the member's header says how many
        member = f"{key}.npy" if f"{key}.npy" in z.zip.namelist() else key
        with z.zip.open(member) as fh:
            shape, dtype = _npy_header(fh)
        _check_table(path, math.prod(shape), 1, dtype.itemsize, what=f"{key!r} claims ")
        return np.asarray(z[key])
    except KeyError:
        raise TrackingFileError(path, f"missing key (keys: {sorted(z.files)[:12]}...)",
                                field=key) from None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise TrackingFileError(path, f"cannot read array: {e}", field=key) from None


def _open_files(files: list[Path], qa: QAReport) -> list[tuple[int, Path, Any]]:
    """(identity, path, open npz) of each file; all must be one recording, ids distinct."""
    opened = []
    stems: dict[str, Path] = {}
    seen: dict[int, Path] = {}
    for f in files:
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
    return opened


def _position_keys(opened: list[tuple[int, Path, Any]], position: str) -> tuple[str, str]:
    """The (x, y) keys of ``position``; for "auto" the first pair that every file holds and
    some file fills with a finite value."""
    if position != "auto":
        return _TREX_POSITIONS[position]
    for kx, ky in _TREX_POSITIONS.values():
        if all(kx in z.files and ky in z.files for _, _, z in opened) and any(
                np.isfinite(_npz_array(z, f, kx)).any() for _, f, z in opened):
            return kx, ky
    f = opened[0][1]
    raise TrackingFileError(f, "no position keys with finite values (looked for "
                            f"{[k for k, _ in _TREX_POSITIONS.values()]})", field="X")


def _identity_rows(ident: int, f: Path, z: Any, kx: str, ky: str, qa: QAReport) -> tuple:
    """(ident, path, frames, xy, time or None, stored row index) of the rows whose frame is a
    non-negative integer; the others are counted as malformed."""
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
    frf = fr.astype(np.float64)
    bad = _not_integer(frf)
    if bad.any():
        b = np.nonzero(bad)[0]
        qa.add_rows("malformed", int(b.size),
                    [RowIssue(f.name, int(j), f"row {j}: frame {float(fr[j]):g} "
                              "is not a non-negative integer") for j in b[:MAX_EXAMPLES]])
    keep = ~bad
    xy = np.stack([x[keep], y[keep]], axis=1).astype(np.float64)
    if miss is not None:
        flagged = (miss[keep] != 0) & np.isfinite(xy).all(axis=1)
        if flagged.any():
            qa.notes.append(f"{f.name}: {int(flagged.sum())} rows flagged missing with "
                            "finite positions; kept as observed")
    return (ident, f, frf[keep].astype(np.int64), xy,
            None if t is None else t[keep].astype(np.float64), np.nonzero(keep)[0])


def _time_axis(frames: np.ndarray, stored: np.ndarray, fps: float | None,
               qa: QAReport) -> tuple[np.ndarray, float | None]:
    """(time [s], fps): frame / fps if given; else the stored times (NaN where no file has
    one) with the frame rate 1 / median step, and frames without a time interpolated or
    extrapolated at that rate."""
    if fps is not None:
        return _time_from_fps(frames, fps), fps
    known = np.isfinite(stored)
    if known.sum() < 2:
        return _time_from_fps(frames, None), None
    kf, kt = frames[known].astype(np.float64), stored[known]
    dts = np.diff(kt) / np.diff(kf)
    dts = dts[np.isfinite(dts) & (dts > 0)]
    fps = float(1.0 / np.median(dts)) if dts.size else None
    time = stored.copy()
    if fps is not None and not known.all():
        time[~known] = np.interp(frames[~known], kf, kt)
        lo, hi = frames < kf[0], frames > kf[-1]
        time[lo] = kt[0] - (kf[0] - frames[lo]) / fps
        time[hi] = kt[-1] + (frames[hi] - kf[-1]) / fps
    if fps is not None:
        qa.notes.append(f"frame rate {fps:.4g} fps from the 'time' key (1/median step)")
    return time, fps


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
    opened = _open_files(files, qa)
    kx, ky = _position_keys(opened, position)
    per_file = [_identity_rows(ident, f, z, kx, ky, qa) for ident, f, z in opened]
    all_frames = np.concatenate([p[2] for p in per_file])
    per_file.sort(key=lambda p: p[0])
    ids = np.array([p[0] for p in per_file], dtype=np.int64)
    frames = _frame_axis(label_src, all_frames, ids.size)
    pos = np.full((frames.size, ids.size, 2), np.nan)
    stored_time = np.full(frames.size, np.nan)
    for col, (_ident, f, fr, xy, t, rows) in enumerate(per_file):
        xy = _sanitize(xy, qa)
        u, first = _first_rows(np.searchsorted(frames, fr), qa, lambda j, f=f, fr=fr,
                               rows=rows: RowIssue(f.name, int(rows[j]), f"row {rows[j]}: duplicate frame {fr[j]} (first kept)"))
        pos[u, col] = xy[first]
        if t is not None:
            tf = t[first]
            ok = np.isfinite(tf) & np.isnan(stored_time[u])
            stored_time[u[ok]] = tf[ok]
    meta: dict[str, Any] = {"position_keys": (kx, ky), "files": [str(p[1]) for p in per_file]}
    time, fps = _time_axis(frames, stored_time, fps, qa)
    return _finish(label_src, "trex", frames, ids, pos, time, fps, "trex_cm", qa, meta,
                   jump_factor, jump_threshold)
