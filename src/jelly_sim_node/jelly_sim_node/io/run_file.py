"""The NetCDF run file: its layout, the writer of a running simulation, and the readers.

Layout (dims ``time``, ``agent``, ``y``, ``x``; names, types, units and long names in
:data:`LAYOUT`): agent variables x, y, theta, bell_phase (time, agent); fields tracer, u, v
(time, y, x) at cell centres; solid (y, x); bell_closures, wall_resets, tracer_mean (time).
Coordinates: time [s], x_centre (x), y_centre (y) [m] (named apart from the agent positions
x, y), agent. Attributes: ``config`` (the full resolved config as JSON, also one
``param.<key>`` attribute per key), ``seed``, ``code_version``.

:class:`NetCDFWriter` writes a run as it goes; :func:`run_dataset` builds the same layout in
memory (for tests, and for tracked footage brought into the analysis); :func:`open_run`,
:func:`run_variable`, :func:`run_times` and :func:`run_tank` read any file in the layout and
name what is missing or malformed (:class:`RunFileError`).

The writer appends frames in blocks (netCDF4's per-call overhead per variable would cost more
than the simulation between two frames) and syncs every block to disk: at most
``BLOCK_FRAMES`` frames or ``BLOCK_SECONDS`` of wall time are held in memory. A run that stops
early (an error, a Ctrl-C) closes the writer, which writes what it holds, so the file keeps
everything computed up to its last frame.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Self

import netCDF4
import numpy as np
import xarray as xr

from jelly_sim_node import __version__
from jelly_sim_node.physics.grid import walled_square

if TYPE_CHECKING:
    from jelly_sim_node.simulation import Frame, Simulation

BLOCK_FRAMES = 64
BLOCK_SECONDS = 2.0


@dataclass(frozen=True)
class Variable:
    """One variable of the run file."""

    dtype: str  # NetCDF / numpy type code
    dims: tuple[str, ...]
    units: str
    long_name: str


AGENT_DIMS = ("time", "agent")
FIELD_DIMS = ("time", "y", "x")
#: Every variable and coordinate of a run file, in the order the writer creates them.
LAYOUT: dict[str, Variable] = {
    "time": Variable("f8", ("time",), "s", "simulated time"),
    "x_centre": Variable("f8", ("x",), "m", "x of cell centres"),
    "y_centre": Variable("f8", ("y",), "m", "y of cell centres"),
    "agent": Variable("i4", ("agent",), "1", "agent index"),
    "solid": Variable("i1", ("y", "x"), "1", "solid (wall) cell mask"),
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


def _attrs(name: str) -> dict[str, str]:
    spec = LAYOUT[name]
    return {"units": spec.units, "long_name": spec.long_name}


# -- writing ---------------------------------------------------------------------------------------

class NetCDFWriter:
    """Writes a simulation's frames to a run file in :data:`LAYOUT`.

    The attributes hold the full resolved config (JSON and one attribute per key), the seed,
    the code version and ``command`` (as ``history``)."""

    def __init__(self, path: str | Path, sim: Simulation, command: str = ""):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        g = sim.grid
        self._fluid = g.fluid
        ds = netCDF4.Dataset(self.path, "w", format="NETCDF4")
        self.ds = ds
        ds.Conventions = "CF-1.10"
        ds.title = "ABP-jellyfish swarm simulation"
        ds.source = f"jelly-twin {__version__}"
        ds.code_version = __version__
        ds.seed = sim.seed
        ds.config = sim.cfg.to_json()
        ds.history = command
        for key, value in sim.cfg.flat().items():
            ds.setncattr(f"param.{key}", json.dumps(value) if isinstance(value, (list, dict))
                         else (int(value) if isinstance(value, bool) else value))
        ds.createDimension("time", None)
        ds.createDimension("agent", sim.n_agents)
        ds.createDimension("y", g.ny)
        ds.createDimension("x", g.nx)

        def var(name, **kw):
            spec = LAYOUT[name]
            v = ds.createVariable(name, spec.dtype, spec.dims, **kw)
            v.units = spec.units
            v.long_name = spec.long_name
            return v

        self.time = var("time")
        self.time.axis = "T"
        xc, yc = var("x_centre"), var("y_centre")
        xc[:], yc[:] = g.x_centres, g.y_centres
        var("agent")[:] = np.arange(sim.n_agents)
        solid = var("solid")
        solid[:] = g.solid.astype(np.int8)
        self.x, self.y, self.theta, self.bell = (var(name) for name in (
            "x", "y", "theta", "bell_phase"))
        grid_kw = {"zlib": True, "complevel": 1, "chunksizes": (1, g.ny, g.nx)}
        self.tracer, self.u, self.v = (var(name, **grid_kw) for name in ("tracer", "u", "v"))
        for v in (self.tracer, self.u, self.v, solid):
            v.coordinates = "y_centre x_centre"
        self.closures = var("bell_closures")
        self.resets = var("wall_resets")
        self.tracer_mean = var("tracer_mean")
        self.n = 0  # frames written to the file
        self._pending: list[Frame] = []
        self._last_flush = time.monotonic()

    def write(self, frame: Frame) -> None:
        self._pending.append(frame)
        if (len(self._pending) >= BLOCK_FRAMES
                or time.monotonic() - self._last_flush > BLOCK_SECONDS):
            self.flush()

    def flush(self) -> None:
        """Write the frames held in memory and sync the file."""
        frames, self._pending = self._pending, []
        self._last_flush = time.monotonic()
        if not frames:
            return
        k0, k1 = self.n, self.n + len(frames)

        def stack(name):
            return np.stack([getattr(f, name) for f in frames])

        self.time[k0:k1] = [f.time for f in frames]
        self.x[k0:k1, :] = stack("x")
        self.y[k0:k1, :] = stack("y")
        self.theta[k0:k1, :] = stack("theta")
        self.bell[k0:k1, :] = stack("bell_phase")
        tracer = stack("tracer")
        self.tracer[k0:k1, :, :] = tracer
        self.u[k0:k1, :, :] = stack("u")
        self.v[k0:k1, :, :] = stack("v")
        self.closures[k0:k1] = [f.bell_closures for f in frames]
        self.resets[k0:k1] = [f.wall_resets for f in frames]
        self.tracer_mean[k0:k1] = tracer[:, self._fluid].mean(axis=1)
        self.n = k1
        self.ds.sync()

    def close(self) -> None:
        if self.ds.isopen():
            self.flush()
            self.ds.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
        "x": (LAYOUT["x"].dims, x, _attrs("x")),
        "y": (LAYOUT["y"].dims, y, _attrs("y")),
        "solid": (LAYOUT["solid"].dims, solid, _attrs("solid")),
    }
    if tracer is not None:
        data["tracer"] = (LAYOUT["tracer"].dims,
                          np.asarray(tracer, dtype=LAYOUT["tracer"].dtype), _attrs("tracer"))
    coords = {
        "time": ("time", np.asarray(time, dtype=LAYOUT["time"].dtype), _attrs("time")),
        "x_centre": ("x", centres, _attrs("x_centre")),
        "y_centre": ("y", centres, _attrs("y_centre")),
        "agent": ("agent", np.arange(x.shape[1], dtype=LAYOUT["agent"].dtype),
                  _attrs("agent")),
    }
    config = config if config is not None else {"tank": {"size": float(size), "cells": cells}}
    return xr.Dataset(data, coords, attrs={"config": json.dumps(config), "seed": int(seed),
                                           "code_version": "synthetic"})


# -- reading ---------------------------------------------------------------------------------------

def open_run(path: str | Path) -> xr.Dataset:
    """Open a run file lazily (times as plain seconds). Raises RunFileError if unreadable."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"{path}: no such run file")
    try:
        return xr.open_dataset(path, decode_times=False, decode_timedelta=False)
    except (OSError, ValueError) as err:
        raise RunFileError(f"{path}: not a readable NetCDF run file ({err})") from err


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
    """(T,) frame times [s] of a run dataset."""
    if "time" not in ds.variables:
        raise RunFileError(f"{source}: run file lacks the coordinate 'time' (time) [s]")
    values = ds["time"].values
    if np.issubdtype(values.dtype, np.timedelta64):
        values = values / np.timedelta64(1, "s")
    times = np.asarray(values, dtype=np.float64)
    if times.size > 1 and not np.all(np.diff(times) > 0):
        raise RunFileError(f"{source}: 'time' is not strictly increasing")
    return times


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
        raise RunFileError(f"{source}: run file lacks the variable 'solid' ('y', 'x') "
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
        raise RunFileError(f"{source}: run file lacks the coordinate 'x_centre' (x) and "
                           f"the variable 'solid' (y, x): cannot tell the grid")
    if size is None:
        raise RunFileError(f"{source}: run file lacks the coordinate 'x_centre' (x) and the "
                           f"attribute 'config' (tank.size): cannot tell the tank size")
    if solid is None:
        solid = np.zeros((cells, cells), dtype=bool)
    if solid.shape != (cells, cells):
        raise RunFileError(f"{source}: 'solid' has shape {solid.shape}, the grid has "
                           f"{cells} x {cells} cells")
    return size, solid
