"""Tracked footage as a run file: :func:`tracks_run` puts calibrated ``Tracks`` into the
run-file layout (positions only, no tracer or flow; the tank all fluid, its walls the tank's
edge) with the QA counts as attributes, so `jelly-sim analyze` and `jelly-sim compare` read
tracked and simulated swarms alike. :func:`is_run_file` tells a NetCDF run file from a
tracking source by its first bytes (a SLEAP analysis file is HDF5 as NetCDF-4 is, and is told
apart by its extension).

Attributes of an imported run: ``source``, ``format``, ``fps``, ``time_offset`` (the first
frame's time in the file [s]; the run's time starts at 0), ``tracked`` = 1, ``qa_<count>``
for each count of ``QAReport.summary`` and ``qa_notes``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from jelly_analysis_node.run_files import run_dataset
from jelly_analysis_node.tracking import Tracks

DEFAULT_CELLS = 41  # density-map cells per side of an imported tank
_NETCDF_SUFFIXES = {".nc", ".nc4", ".cdf", ".netcdf"}
_CLASSIC_MAGIC = b"CDF"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def is_run_file(path: str | Path) -> bool:
    """True for a NetCDF file (a run file, or one that claims to be), False for anything the
    tracking readers take (folders, text, .npy/.npz, SLEAP .h5)."""
    p = Path(path)
    if p.suffix.lower() in _NETCDF_SUFFIXES:
        return True
    if not p.is_file():
        return False
    with open(p, "rb") as fh:
        head = fh.read(8)
    if head.startswith(_CLASSIC_MAGIC):
        return True
    return head == _HDF5_MAGIC and p.suffix.lower() not in (".h5", ".hdf5")


def tracks_run(tracks: Tracks, tank_size: float, *, cells: int = DEFAULT_CELLS
               ) -> xr.Dataset:
    """The run dataset of ``tracks`` (in tank metres, with frame times) in a square tank of
    edge ``tank_size`` [m] on ``cells`` x ``cells`` density cells.

    Raises ValueError if the tracks are not in metres or have no frame times."""
    if tracks.units != "m":
        raise ValueError(f"{tracks.source}: positions are in {tracks.units}, not tank metres "
                         "(calibrate them first)")
    if not np.isfinite(tracks.time).all():
        raise ValueError(f"{tracks.source}: the frame rate is unknown: give --fps HZ")
    time = tracks.time - tracks.time[0]
    ds = run_dataset(tracks.positions[..., 0], tracks.positions[..., 1], time,
                     size=float(tank_size), solid=np.zeros((cells, cells), dtype=np.int8),
                     config={"tank": {"size": float(tank_size), "cells": int(cells)},
                             "agents": {"n": tracks.n_ids}})
    ds.attrs.update({"source": tracks.source, "format": tracks.format,
                     "fps": float(tracks.fps) if tracks.fps else np.nan,
                     "time_offset": float(tracks.time[0]), "tracked": 1,
                     "code_version": "imported", "history": f"imported from {tracks.source}",
                     "qa_notes": "; ".join(tracks.qa.notes)})
    for key, value in tracks.qa.summary().items():
        if key not in ("source", "format"):
            ds.attrs[f"qa_{key}"] = value
    ds["agent"].attrs["tracker_ids"] = json.dumps([int(i) for i in tracks.ids])
    return ds
