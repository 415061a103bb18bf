"""Delimited-text tracking files: plain CSV, MOTChallenge-style boxes and FastTrack's
``tracking.txt``. One reader handles the family: sniffing the delimiter and header, mapping
header names onto columns, parsing rows (counting the malformed ones), and the formats' own
row rules.

- ``csv``: plain ``frame,id,x,y`` (comma, tab, semicolon or whitespace; optional header whose
  names may be e.g. frame/id/x/y, track_id, pos_x ...; extra columns are ignored).
- ``mot``: MOTChallenge-style ``frame,id,bb_left,bb_top,bb_width,bb_height,conf,...``; the
  position is the box centre. ``id == -1`` rows (untracked detections) and rows with
  ``conf < min_conf`` (if given) are counted as ignored.
- ``fasttrack``: FastTrack ``tracking.txt`` (tab-separated, header, one row per detection);
  ``part="body"`` (default), ``"head"`` or ``"tail"`` picks xBody/yBody, xHead/... .
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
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
    _finish,
    _not_integer,
    _sanitize,
    _table_from_rows,
)

FASTTRACK_FILE = "tracking.txt"  # FastTrack's output name inside its result folder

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
_MOT_REQUIRED = ("frame", "id", "left", "top", "w", "h")
_MOT_POSITIONS = {"frame": 0, "id": 1, "left": 2, "top": 3, "w": 4, "h": 5, "conf": 6}
_FASTTRACK_FRAME, _FASTTRACK_ID = "imageNumber", "id"
_FASTTRACK_PARTS = {"body": ("xBody", "yBody"), "head": ("xHead", "yHead"),
                    "tail": ("xTail", "yTail")}
_FLOAT_EXACT = 2**53  # beyond it a float no longer holds every integer


# ---------------------------------------------------------------- sniffing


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
    """(numbered content lines, delimiter (None = whitespace), header or None)."""
    lines = _content_lines(path)
    if not lines:
        raise TrackingFileError(path, "no data rows (only comments or blank lines)")
    delim = _sniff_delimiter(lines[0][1])
    toks = _split(lines[0][1], delim)
    header = toks if not all(_is_number(t) for t in toks) else None
    return lines, delim, header


def detect_text_format(path: Path) -> str:
    """"fasttrack", "mot" or "csv" from the header names, or from the number of fields of a
    headerless file; TrackingFileError if unclear."""
    lines, delim, header = _sniff_text(path)
    if header is not None:
        low = {h.strip().lower() for h in header}
        fasttrack = (_FASTTRACK_FRAME, _FASTTRACK_ID, *_FASTTRACK_PARTS["body"])
        if {c.lower() for c in fasttrack} <= low:
            return "fasttrack"
        if {_MOT_ALIASES["left"][0], _MOT_ALIASES["top"][0]} <= low:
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


# ---------------------------------------------------------------- columns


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


def _header_columns(path: Path, fmt: str, header: list[str], part: str) -> dict[str, int]:
    """Column index of each role (frame, id, x, y or the box) from the header names."""
    if fmt == "fasttrack":
        if part not in _FASTTRACK_PARTS:
            raise ValueError(f"part must be one of {list(_FASTTRACK_PARTS)}, got {part!r}")
        xk, yk = _FASTTRACK_PARTS[part]
        aliases = {"frame": (_FASTTRACK_FRAME.lower(),), "id": (_FASTTRACK_ID,),
                   "x": (xk.lower(),), "y": (yk.lower(),)}
        return _resolve_columns(path, header, aliases, aliases)
    if fmt == "mot":
        return _resolve_columns(path, header, _MOT_ALIASES, _MOT_REQUIRED)
    return _resolve_columns(path, header, _CSV_ALIASES, _CSV_ALIASES)


def _positional_columns(path: Path, fmt: str, n_fields: int, line: int) -> dict[str, int]:
    """Column index of each role in a headerless file (the formats' fixed order)."""
    if fmt == "fasttrack":
        raise TrackingFileError(path, "FastTrack tracking.txt needs its header line", line=1)
    if fmt == "mot":
        if n_fields < 6:
            raise TrackingFileError(path, f"MOT rows need >= 6 fields "
                                    "(frame,id,bb_left,bb_top,bb_width,bb_height), got "
                                    f"{n_fields}", line=line)
        return {k: v for k, v in _MOT_POSITIONS.items() if v < n_fields}
    if n_fields < 4:
        raise TrackingFileError(path, f"rows need >= 4 fields (frame,id,x,y), got "
                                f"{n_fields}", line=line)
    return {"frame": 0, "id": 1, "x": 2, "y": 3}


# ---------------------------------------------------------------- rows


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
        qa.add_rows("malformed", len(bad), bad)
        vals = np.array(good_vals, dtype=np.float64).reshape(-1, len(idx))
        nums = np.array(good_lines, dtype=np.int64)
    return {n: vals[:, j] for j, n in enumerate(names)}, nums


def _reject(mask: np.ndarray, cols: dict[str, np.ndarray], lines: np.ndarray,
            reason: Callable[[int], str], qa: QAReport, category: str,
            file_label: str) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Drops the rows where ``mask`` and counts them as ``category`` (see QAReport.add_rows),
    ``reason(row index)`` saying why."""
    if not mask.any():
        return cols, lines
    bad = np.nonzero(mask)[0]
    qa.add_rows(category, int(bad.size),
                [RowIssue(file_label, int(lines[j]), reason(j)) for j in bad[:MAX_EXAMPLES]])
    keep = ~mask
    return {k: v[keep] for k, v in cols.items()}, lines[keep]


def _integer_column(cols: dict[str, np.ndarray], lines: np.ndarray, name: str, qa: QAReport,
                    label: str, allow_negative: bool) -> tuple[dict[str, np.ndarray], np.ndarray]:
    v = cols[name]
    bad = _not_integer(v, allow_negative) | (np.abs(v) > _FLOAT_EXACT)
    kind = "an integer" if allow_negative else "a non-negative integer"
    return _reject(bad, cols, lines, lambda j: f"field {name!r} must be {kind}, got {v[j]:g}",
                   qa, "malformed", label)


def _mot_centres(cols: dict[str, np.ndarray], nums: np.ndarray, qa: QAReport, label: str,
                 min_conf: float | None) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Drops untracked, low-confidence and negative-size boxes; (cols, lines, box centres)."""
    cols, nums = _reject(cols["id"] == -1, cols, nums, lambda j: "id -1 (untracked detection)",
                         qa, "ignored", label)
    if min_conf is not None and "conf" in cols:
        c = cols["conf"]
        cols, nums = _reject(c < min_conf, cols, nums,
                             lambda j: f"conf {c[j]:g} < min_conf {min_conf:g}", qa, "ignored",
                             label)
    with np.errstate(invalid="ignore"):
        neg = (cols["w"] < 0) | (cols["h"] < 0)
    w, h = cols["w"], cols["h"]
    cols, nums = _reject(neg, cols, nums, lambda j: f"negative box size {w[j]:g} x {h[j]:g}",
                         qa, "malformed", label)
    xy = np.stack([cols["left"] + 0.5 * cols["w"], cols["top"] + 0.5 * cols["h"]], axis=1)
    return cols, nums, xy


# ---------------------------------------------------------------- the readers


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
        columns = _header_columns(path, fmt, header, part)
    else:
        n_fields = len(_split(lines[0][1], delim))
        columns = _positional_columns(path, fmt, n_fields, lines[0][0])
    if not lines:
        raise TrackingFileError(path, "no data rows after the header")
    cols, nums = _parse_rows(path, lines, delim, columns, n_fields, qa)
    qa.rows = len(lines)
    cols, nums = _integer_column(cols, nums, "frame", qa, label, allow_negative=False)
    cols, nums = _integer_column(cols, nums, "id", qa, label, allow_negative=True)
    if fmt == "mot":
        cols, nums, xy = _mot_centres(cols, nums, qa, label, min_conf)
    else:
        xy = np.stack([cols["x"], cols["y"]], axis=1)
    ids = cols["id"].astype(np.int64)
    neg = ids < 0
    cols, nums = _reject(neg, cols, nums, lambda j: f"negative id {ids[j]}", qa, "malformed",
                         label)
    xy, ids = xy[~neg], ids[~neg]
    if ids.size == 0:
        first = qa.malformed_examples[0] if qa.malformed_examples else None
        raise TrackingFileError(path, "no valid data rows" + (f" (first problem: {first.reason})"
                                                              if first else ""),
                                line=first.line if first else None)
    xy = _sanitize(xy, qa)
    frames, uid, pos = _table_from_rows(path, cols["frame"].astype(np.int64), ids, xy, nums, qa,
                                        label)
    units = "px" if fmt in ("fasttrack", "mot") else "file units"
    meta: dict[str, Any] = {"header": header, "delimiter": delim}
    if fmt == "fasttrack":
        meta["part"] = part
    return _finish(path, fmt, frames, uid, pos, None, fps, units, qa, meta, jump_factor,
                   jump_threshold)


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
    """FastTrack ``tracking.txt`` or its folder (px, image y down; no frame rate in the file)."""
    p = Path(path)
    if p.is_dir():
        p = p / FASTTRACK_FILE
    return _read_text(p, "fasttrack", fps=fps, part=part, jump_factor=jump_factor,
                      jump_threshold=jump_threshold)
