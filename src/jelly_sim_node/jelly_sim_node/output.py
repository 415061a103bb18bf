"""Output writers: NetCDF (CF-style) run files, written frame by frame.

Each frame is appended and flushed as it comes, so a run that stops early (an error, a
Ctrl-C) keeps everything computed up to its last frame.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Self

import netCDF4
import numpy as np

from . import __version__
from .simulation import Frame, Simulation


class NetCDFWriter:
    """Run file with dims (time, agent, y, x).

    Variables: x, y, theta, bell_phase (time, agent); tracer, u, v (time, y, x) at cell
    centres; solid (y, x); bell_closures, wall_resets, tracer_mean (time). Coordinates:
    time [s], x_centre (x), y_centre (y) [m] (named apart from the agent positions x, y).
    Attributes: the full resolved config (JSON and one attribute per key), seed, version."""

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

        def var(name, dtype, dims, units, long_name, **kw):
            v = ds.createVariable(name, dtype, dims, **kw)
            v.units = units
            v.long_name = long_name
            return v

        self.time = var("time", "f8", ("time",), "s", "simulated time")
        self.time.axis = "T"
        xc = var("x_centre", "f8", ("x",), "m", "x of cell centres")
        yc = var("y_centre", "f8", ("y",), "m", "y of cell centres")
        xc[:], yc[:] = g.x_centres, g.y_centres
        agent = var("agent", "i4", ("agent",), "1", "agent index")
        agent[:] = np.arange(sim.n_agents)
        solid = var("solid", "i1", ("y", "x"), "1", "solid (wall) cell mask")
        solid[:] = g.solid.astype(np.int8)
        agents = ("time", "agent")
        self.x = var("x", "f8", agents, "m", "agent x position")
        self.y = var("y", "f8", agents, "m", "agent y position")
        self.theta = var("theta", "f8", agents, "rad", "heading")
        self.bell = var("bell_phase", "f8", agents, "rad", "bell phase (0 = closed bell)")
        grid_kw = {"zlib": True, "complevel": 1, "chunksizes": (1, g.ny, g.nx)}
        grids = ("time", "y", "x")
        self.tracer = var("tracer", "f4", grids, "1", "signalling tracer phi", **grid_kw)
        self.u = var("u", "f4", grids, "m s-1", "flow x velocity at cell centres", **grid_kw)
        self.v = var("v", "f4", grids, "m s-1", "flow y velocity at cell centres", **grid_kw)
        for v in (self.tracer, self.u, self.v, solid):
            v.coordinates = "y_centre x_centre"
        self.closures = var("bell_closures", "i8", ("time",), "1", "bell closures so far")
        self.resets = var("wall_resets", "i8", ("time",), "1", "wall resets so far")
        self.tracer_mean = var("tracer_mean", "f8", ("time",), "1", "fluid-cell mean of phi")
        self.n = 0
        self._last_sync = time.monotonic()

    def write(self, frame: Frame) -> None:
        k = self.n
        self.time[k] = frame.time
        self.x[k, :] = frame.x
        self.y[k, :] = frame.y
        self.theta[k, :] = frame.theta
        self.bell[k, :] = frame.bell_phase
        self.tracer[k, :, :] = frame.tracer
        self.u[k, :, :] = frame.u
        self.v[k, :, :] = frame.v
        self.closures[k] = frame.bell_closures
        self.resets[k] = frame.wall_resets
        self.tracer_mean[k] = float(frame.tracer[self._fluid].mean())
        self.n += 1
        now = time.monotonic()
        if now - self._last_sync > 2.0:  # bound what a hard kill can lose, without a sync per frame
            self.ds.sync()
            self._last_sync = now

    def close(self) -> None:
        if self.ds.isopen():
            self.ds.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
