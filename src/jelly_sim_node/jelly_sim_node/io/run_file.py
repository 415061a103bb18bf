"""Output writers: NetCDF (CF-style) run files.

Frames are appended in blocks (netCDF4's per-call overhead per variable would cost more
than the simulation between two frames) and every block is synced to disk: at most
``BLOCK_FRAMES`` frames or ``BLOCK_SECONDS`` of wall time are held in memory. A run that stops
early (an error, a Ctrl-C) closes the writer, which writes what it holds, so the file keeps
everything computed up to its last frame.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Self

import netCDF4
import numpy as np

from jelly_sim_node import __version__
from jelly_sim_node.simulation import Frame, Simulation

BLOCK_FRAMES = 64
BLOCK_SECONDS = 2.0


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
