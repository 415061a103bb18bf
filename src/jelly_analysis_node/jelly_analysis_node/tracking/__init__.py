"""Readers for real animal-tracking outputs, a common ``Tracks`` table, a QA report, and the
calibration from tracker units to tank metres. ROS-free (numpy, PyYAML; h5py for SLEAP).

``load_tracks(source, format=None)`` detects the format (``format=`` overrides), reads the
file(s) into ``Tracks`` and, with a calibration, maps them to tank metres. Formats, each with
its reader in its own module:

- ``trex`` (``trex``): TRex per-individual ``.npz`` files of one recording (a folder, a
  glob, a list of files or one file);
- ``idtracker`` (``idtracker``): idtracker.ai ``trajectories.npy``, read without running
  pickled code;
- ``fasttrack``, ``csv``, ``mot`` (``text_formats``): FastTrack ``tracking.txt``, plain
  ``frame,id,x,y`` text and MOTChallenge-style boxes;
- ``sleap`` (``sleap``): SLEAP analysis HDF5.

``tracks`` holds the ``Tracks`` table, its ``QAReport`` (what is counted, and the id-switch
heuristic), the table-building steps all readers share and ``tracks_from_frames`` (a table
from a stream of frames, such as a bag's messages); ``calibration`` holds
``Calibration`` (scale/offset or homography, YAML).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from jelly_analysis_node.tracking.calibration import Calibration, CalibrationError
from jelly_analysis_node.tracking.idtracker import IDTRACKER_FILES, read_idtracker
from jelly_analysis_node.tracking.sleap import read_sleap
from jelly_analysis_node.tracking.text_formats import (
    FASTTRACK_FILE,
    detect_text_format,
    read_csv,
    read_fasttrack,
    read_mot,
)
from jelly_analysis_node.tracking.tracks import (
    DEFAULT_JUMP_FACTOR,
    QAReport,
    RowIssue,
    TrackingFileError,
    Tracks,
    _record_outside,
    count_outside,
    tracks_from_frames,
)
from jelly_analysis_node.tracking.trex import is_identity_file, read_trex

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
    "tracks_from_frames",
]

_READERS = {"trex": read_trex, "idtracker": read_idtracker, "fasttrack": read_fasttrack,
            "sleap": read_sleap, "csv": read_csv, "mot": read_mot}
FORMATS = tuple(_READERS)
_TEXT_EXT = {".txt", ".csv", ".tsv", ".dat", ".mot"}


def detect_format(source: Any) -> str:
    """One of FORMATS, from the extension and contents; TrackingFileError if unclear."""
    if isinstance(source, (list, tuple)):
        return "trex"
    s = str(source)
    if any(c in s for c in "*?[") and not Path(s).exists():
        return "trex"
    p = Path(s)
    if p.is_dir():
        if any(is_identity_file(f.name) for f in p.glob("*.npz")):
            return "trex"
        if (p / FASTTRACK_FILE).exists():
            return "fasttrack"
        if any((p / c).exists() for c in IDTRACKER_FILES):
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
        return detect_text_format(p)
    raise TrackingFileError(p, f"unknown extension {suf!r}; pass format= one of {FORMATS}")


def load_tracks(source: Any, format: str | None = None, *, fps: float | None = None,
                calibration: Calibration | str | Path | None = None,
                tank_size: float | Sequence[float] | None = None,
                jump_factor: float = DEFAULT_JUMP_FACTOR, jump_threshold: float | None = None,
                **options: Any) -> Tracks:
    """Read any supported tracking output into ``Tracks``.

    ``format`` overrides detection. ``options`` go to the reader: ``position`` (trex),
    ``part`` (fasttrack), ``node`` (sleap), ``min_conf`` (mot). With ``calibration`` (a
    Calibration or a YAML path) the result is in tank metres and points outside the tank
    (``tank_size`` or the calibration's) are counted; with only ``tank_size`` they are
    counted in the file's units."""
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
        _record_outside(tracks.qa, tracks.positions, tank_size, tracks.frames, tracks.ids)
    return tracks
