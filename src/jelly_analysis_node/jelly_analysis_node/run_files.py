"""The run file: the NetCDF layout the simulation writes (``jelly_sim_node.io.run_file``)
and the analysis reads, its readers, and `run_dataset` for positions from elsewhere.

Layout (dims ``time``, ``agent``, ``y_centre``, ``x_centre``; names, types, units and long
names in :data:`LAYOUT`): agent variables x, y, theta, bell_phase (time, agent); fields
tracer, u, v (time, y_centre, x_centre) at cell centres; solid (y_centre, x_centre);
bell_closures, wall_resets, tracer_mean (time). Coordinates: time [s], and the cell centres
x_centre, y_centre [m], each the coordinate variable of its dimension (CF axes X and Y;
named apart from the agent positions x, y, so ``ds.tracer.sel(x_centre=15,
method="nearest")`` works), agent. Files written before the grid dimensions were named so
(dims ``y``, ``x``) are read into this layout by :func:`open_run`. Attributes: ``config`` (the full resolved config as JSON, also one
``param.<key>`` attribute per key), ``seed``, ``code_version``, ``frames_complete`` (the
frames written in full; frames beyond it were cut short by a full disk or a crash, and
:func:`open_run` drops them, counting them in the attribute ``frames_incomplete``).

The layout lives here, with its reader, so that the analysis reads simulated and tracked
swarms without the simulator installed. :func:`run_dataset` builds the layout in memory (for
tests, and for tracked footage brought into the analysis); :func:`open_run`,
:func:`run_variable`, :func:`run_times` and :func:`run_tank` read any file in the layout and
name what is missing or malformed (:class:`RunFileError`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from jelly_analysis_node.statistics.tank import walled_square


@dataclass(frozen=True)
class Variable:
    """One variable of the run file."""

    dtype: str  # NetCDF / numpy type code
    dims: tuple[str, ...]
    units: str
    long_name: str


AGENT_DIMS = ("time", "agent")
GRID_DIMS = ("y_centre", "x_centre")
FIELD_DIMS = ("time", *GRID_DIMS)
#: Every variable and coordinate of a run file, in the order the writer creates them.
LAYOUT: dict[str, Variable] = {
    "time": Variable("f8", ("time",), "s", "simulated time"),
    "x_centre": Variable("f8", ("x_centre",), "m", "x of cell centres"),
    "y_centre": Variable("f8", ("y_centre",), "m", "y of cell centres"),
    "agent": Variable("i4", ("agent",), "1", "agent index"),
    "solid": Variable("i1", GRID_DIMS, "1", "solid (wall) cell mask"),
    "x": Variable("f8", AGENT_DIMS, "m", "agent x position"),
    "y": Variable("f8", AGENT_DIMS, "m", "agent y position"),
    "theta": Variable("f8", AGENT_DIMS, "rad", "heading"),
    "bell_phase": Variable("f8", AGENT_DIMS, "rad", "bell phase (0 = closed bell)"),
    "tracer": Variable("f4", FIELD_DIMS, "1", "signalling tracer phi"),
    "u": Variable("f4", FIELD_DIMS, "m s-1", "flow x velocity at cell centres"),
    "v": Variable("f4", FIELD_DIMS, "m s-1", "flow y velocity at cell centres"),
    "bell_closures": Variable("i8", ("time",), "1", "bell closures so far"),
    "wall_resets": Variable("i8", ("time",), "1", "wall resets so far"),
    "tracer_mean": Variable("f8", ("time",), "1", "fluid-cell mean of phi"),
}


class RunFileError(ValueError):
    """A run file that cannot be analysed: names the file and the missing or bad variable."""


def variable_attrs(name: str) -> dict[str, str]:
    """The units and long name of a variable of :data:`LAYOUT`, as NetCDF attributes."""
    spec = LAYOUT[name]
    return {"units": spec.units, "long_name": spec.long_name}


def run_dataset(x: np.ndarray, y: np.ndarray, time: np.ndarray, *, size: float,
                cells: int = 41, solid: np.ndarray | None = None,
                tracer: np.ndarray | None = None, config: dict | None = None,
                seed: int = 0) -> xr.Dataset:
    """A dataset in the run-file layout, from agent positions (and optionally the tracer).

    For tests, and for bringing tracked footage into the analysis.

    Args:
        x, y: (T, N) agent positions [m], NaN for lost tracks.
        time: (T,) frame times [s].
        size: tank edge [m]; the tank spans [0, size]^2, origin south-west.
        cells: grid cells per side (ignored if ``solid`` is given).
        solid: (ny, nx) wall mask (1 = wall); default the outer ring of cells.
        tracer: (T, ny, nx) tracer at the cell centres, or None (positions-only data).
        config: parameter tree stored as the JSON attribute ``config``; default
            ``{"tank": {"size": size, "cells": cells}}``.
        seed: stored as the attribute ``seed``.
    """
    x = np.asarray(x, dtype=LAYOUT["x"].dtype)
    y = np.asarray(y, dtype=LAYOUT["y"].dtype)
    if solid is None:
        solid = walled_square(cells)
    solid = np.asarray(solid).astype(LAYOUT["solid"].dtype)
    cells = solid.shape[1]
    centres = (np.arange(cells) + 0.5) * (size / cells)
    data = {
        "x": (LAYOUT["x"].dims, x, variable_attrs("x")),
        "y": (LAYOUT["y"].dims, y, variable_attrs("y")),
        "solid": (LAYOUT["solid"].dims, solid, variable_attrs("solid")),
    }
    if tracer is not None:
        data["tracer"] = (LAYOUT["tracer"].dims, np.asarray(tracer, dtype=LAYOUT["tracer"].dtype),
                          variable_attrs("tracer"))
    coords = {
        "time": ("time", np.asarray(time, dtype=LAYOUT["time"].dtype),
                 variable_attrs("time")),
        "x_centre": ("x_centre", centres, {**variable_attrs("x_centre"), "axis": "X"}),
        "y_centre": ("y_centre", centres, {**variable_attrs("y_centre"), "axis": "Y"}),
        "agent": ("agent", np.arange(x.shape[1], dtype=LAYOUT["agent"].dtype),
                  variable_attrs("agent")),
    }
    config = config if config is not None else {"tank": {"size": float(size), "cells": cells}}
    return xr.Dataset(data, coords, attrs={"config": json.dumps(config), "seed": int(seed),
                                           "code_version": "synthetic"})


# -- reading ---------------------------------------------------------------------------------------

def open_run(path: str | Path) -> xr.Dataset:
    """Open a run file lazily (times as plain seconds). Raises RunFileError if unreadable.

    Frames beyond the attribute ``frames_complete`` (never completed) are left out; their
    number is the attribute ``frames_incomplete`` (see :func:`incomplete_note`)."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"{path}: no such run file")
    try:
        ds = xr.open_dataset(path, decode_times=False, decode_timedelta=False)
    except (OSError, ValueError) as err:
        raise RunFileError(f"{path}: not a readable NetCDF run file ({err})") from err
    ds = _with_centre_dims(ds)
    complete = ds.attrs.get("frames_complete")
    if complete is None or "time" not in ds.dims or int(complete) >= ds.sizes["time"]:
        return ds
    trimmed = ds.isel(time=slice(0, int(complete)))
    trimmed.attrs["frames_incomplete"] = ds.sizes["time"] - int(complete)
    trimmed.set_close(ds.close)
    return trimmed


def _with_centre_dims(ds: xr.Dataset) -> xr.Dataset:
    """A file of the earlier layout (grid dims ``y``, ``x``) with its grid dims renamed after
    their coordinate variables; other files unchanged."""
    old = {d: f"{d}_centre" for d in ("x", "y")
           if f"{d}_centre" in ds.variables and ds[f"{d}_centre"].dims == (d,)}
    if not old:
        return ds
    renamed = ds.swap_dims(old)
    renamed = renamed.reset_coords([n for n in old if n in renamed.coords])  # agents x, y
    renamed.set_close(ds.close)
    return renamed


def incomplete_note(ds: xr.Dataset, source: str = "run") -> str | None:
    """A line saying how many frames of a run :func:`open_run` left out, or None."""
    dropped = ds.attrs.get("frames_incomplete")
    if not dropped:
        return None
    return (f"{source}: {dropped} frame(s) never completed (the run was cut short while "
            f"writing them) are ignored; {ds.sizes['time']} complete frame(s) are used")


def run_variable(ds: xr.Dataset, name: str, source: str = "run", hint: str = ""
                 ) -> xr.DataArray:
    """The variable ``name`` of a run dataset, with its dims in the layout's order.

    Raises RunFileError (naming ``source``, the variable and its dims, then ``hint``) if the
    variable is absent or has other dims."""
    dims = LAYOUT[name].dims
    if name not in ds.variables:
        raise RunFileError(f"{source}: run file lacks the variable '{name}' {dims}{hint}")
    if set(ds[name].dims) != set(dims):
        raise RunFileError(f"{source}: variable '{name}' has dims {ds[name].dims}, "
                           f"expected {dims}")
    return ds[name].transpose(*dims)


def run_times(ds: xr.Dataset, source: str = "run") -> np.ndarray:
    """(T,) frame times [s] of a run dataset, at least one."""
    if "time" not in ds.variables:
        raise RunFileError(f"{source}: run file lacks the coordinate 'time' (time) [s]")
    values = ds["time"].values
    if values.size == 0:
        raise RunFileError(f"{source}: run file holds no frames (an empty 'time')")
    if np.issubdtype(values.dtype, np.timedelta64):
        values = values / np.timedelta64(1, "s")
    times = np.asarray(values, dtype=np.float64)
    if times.size > 1 and not np.all(np.diff(times) > 0):
        raise RunFileError(f"{source}: 'time' is not strictly increasing")
    return times


def run_config(ds: xr.Dataset, source: str = "run") -> dict[str, Any]:
    """The run's ``config`` attribute as a dict ({} if the file has none)."""
    if "config" not in ds.attrs:
        return {}
    try:
        config = json.loads(ds.attrs["config"])
    except ValueError as err:
        raise RunFileError(f"{source}: attribute 'config' is not JSON ({err})") from err
    if not isinstance(config, dict):
        raise RunFileError(f"{source}: attribute 'config' is not a JSON object")
    return config


def run_tank(ds: xr.Dataset, source: str = "run", need_solid: bool = True
             ) -> tuple[float, np.ndarray]:
    """The tank of a run: (size [m], solid (cells, cells) bool wall mask).

    The size comes from the ``config`` attribute (tank.size) or, failing that, from the cell
    centres ``x_centre``; the cells from ``x_centre``, ``solid`` or tank.cells; the wall mask
    from ``solid`` (all fluid if absent and ``need_solid`` is False)."""
    size = config_cells = None
    if "config" in ds.attrs:
        try:
            tank = json.loads(ds.attrs["config"])["tank"]
            size = float(tank["size"])
            config_cells = int(tank["cells"]) if "cells" in tank else None
        except (ValueError, KeyError, TypeError) as err:
            raise RunFileError(f"{source}: attribute 'config' has no readable tank.size "
                               f"({err})") from err
    if "solid" in ds.variables:
        solid = run_variable(ds, "solid", source).values.astype(bool)
    elif need_solid:
        raise RunFileError(f"{source}: run file lacks the variable 'solid' {GRID_DIMS} "
                           f"(pass --positions-only to analyse positions alone)")
    else:
        solid = None
    if "x_centre" in ds.variables:
        centres = np.asarray(ds["x_centre"].values, dtype=np.float64)
        from_centres = float(centres[0] + centres[-1])  # centres at (i + 1/2) dx
        if size is None:
            size = from_centres
        elif not np.isclose(size, from_centres, rtol=1e-6):
            raise RunFileError(f"{source}: config tank.size = {size} m disagrees with the "
                               f"cell centres 'x_centre' (spanning {from_centres} m)")
        cells = centres.size
    elif solid is not None:
        cells = solid.shape[1]
    elif config_cells is not None:
        cells = config_cells
    else:
        raise RunFileError(f"{source}: run file lacks the coordinate 'x_centre' and the "
                           f"variable 'solid' {GRID_DIMS}: cannot tell the grid")
    if size is None:
        raise RunFileError(f"{source}: run file lacks the coordinate 'x_centre' and the "
                           f"attribute 'config' (tank.size): cannot tell the tank size")
    if solid is None:
        solid = np.zeros((cells, cells), dtype=bool)
    if solid.shape != (cells, cells):
        raise RunFileError(f"{source}: 'solid' has shape {solid.shape}, the grid has "
                           f"{cells} x {cells} cells")
    return size, solid
