"""How ``jelly-sim`` subcommands take a tracking source (TRex, idtracker.ai, FastTrack, SLEAP,
CSV, MOT; anything the bridge reads): the options ``--format``, ``--calibration``,
``--tank-size`` and ``--fps`` (:func:`add_tracking_args`), and the reading of the tracks in
tank metres with the tank's size (:func:`load_tank_tracks`), shared by ``fit``, ``import``,
``analyze`` and ``compare``."""

from __future__ import annotations

import argparse
from pathlib import Path

from jelly_analysis_node.tracked_runs import DEFAULT_CELLS, is_run_file, tracks_run
from jelly_analysis_node.tracking import FORMATS, TrackingFileError, Tracks, load_tracks
from jelly_analysis_node.tracking.calibration import Calibration, CalibrationError


class TrackingSourceError(ValueError):
    """A tracking source that cannot be read into tank metres; the message names why."""


#: What a command reading tracks catches and reports as one line (exit 2).
TRACKING_ERRORS = (TrackingSourceError, TrackingFileError, CalibrationError)


def add_tracking_args(parser: argparse.ArgumentParser, *, cells: bool = False) -> None:
    """``--format``, ``--calibration``, ``--tank-size``, ``--fps`` (and ``--cells``)."""
    parser.add_argument("--format", choices=FORMATS,
                        help="tracking format (default: detected)")
    parser.add_argument("--calibration", metavar="CAL.yaml",
                        help="tracker units -> tank metres, with the tank's size")
    parser.add_argument("--tank-size", type=float, metavar="M",
                        help="the tank's edge between its walls [m]; without --calibration "
                             "the tracks' extent is scaled to it")
    parser.add_argument("--fps", type=float, metavar="HZ",
                        help="frame rate, for files that do not store it")
    if cells:
        parser.add_argument("--cells", type=int, default=DEFAULT_CELLS, metavar="N",
                            help=f"density-map cells per side of the tank (default "
                                 f"{DEFAULT_CELLS})")


def load_tank_tracks(source: str | Path, args: argparse.Namespace,
                     default_size: float | None = None) -> tuple[Tracks, float]:
    """(tracks in tank metres, the tank's inner edge [m]) of the tracking ``source``, read
    with the options of :func:`add_tracking_args`; ``default_size`` [m] is the tank's edge
    when neither ``--tank-size`` nor the calibration says it."""
    if not Path(source).exists() and not any(c in str(source) for c in "*?["):
        raise TrackingSourceError(f"{source}: no such file or folder")
    cal = Calibration.from_yaml(args.calibration) if args.calibration else None
    size = args.tank_size
    if size is None and cal is not None:
        size = cal.tank_size
        if size is None and default_size is None:
            raise TrackingSourceError(f"{args.calibration}: the calibration names no "
                                      "tank_size; give --tank-size M")
    if size is None:
        size = default_size
    if size is None:
        raise TrackingSourceError("the tank's size is unknown: give --calibration CAL.yaml "
                                  "(with tank_size) or --tank-size M")
    if isinstance(size, tuple):
        if size[0] != size[1]:
            raise TrackingSourceError(f"the tank is {size[0]:g} x {size[1]:g} m; the twin's "
                                      "tank is square: give --tank-size M")
        size = size[0]
    if not size > 0:
        raise TrackingSourceError(f"the tank's size must be positive, got {size:g} m")
    tracks = load_tracks(source, args.format, fps=args.fps, calibration=cal,
                         tank_size=size if cal is not None else None)
    if tracks.units != "m":
        tracks = tracks.calibrated(Calibration.fit_extent(tracks, size), size)
        tracks.qa.notes.append(f"no calibration: the tracks' extent is scaled to the "
                               f"{size:g} m tank")
    return tracks, float(size)


def import_source(source: str | Path, args: argparse.Namespace,
                  default_size: float | None = None, cells: int | None = None):
    """The run dataset (``tracked_runs.tracks_run``) of a tracking source."""
    tracks, size = load_tank_tracks(source, args, default_size)
    try:
        return tracks_run(tracks, size, cells=cells or getattr(args, "cells", DEFAULT_CELLS))
    except ValueError as err:
        raise TrackingSourceError(str(err)) from err


def is_tracking_source(path: str | Path) -> bool:
    """Anything but a NetCDF file is taken for a tracking source."""
    return not is_run_file(path)
