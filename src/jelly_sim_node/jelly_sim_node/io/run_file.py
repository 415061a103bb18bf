"""The writer of run files: a running simulation's frames, appended as it goes, in the
layout of ``jelly_analysis_node.run_files`` (where the layout and its readers live).

The writer appends frames in blocks (netCDF4's per-call overhead per variable would cost more
than the simulation between two frames) and syncs every block to disk: at most
``BLOCK_FRAMES`` frames or ``BLOCK_SECONDS`` of wall time are held in memory. A run that stops
early (an error, a Ctrl-C) closes the writer, which writes what it holds, so the file keeps
everything computed up to its last frame.

The attribute ``frames_complete`` counts the frames written in full; it is updated after each
block, so a block cut short (a full disk, a crash in the middle of a write) leaves frames the
reader ignores (``jelly_analysis_node.run_files.open_run``). Before each block the writer checks
that the folder's free space holds it (with a margin) and raises ENOSPC naming the file if not,
so that a full disk stops the run between two blocks, not in the middle of one.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Self

import netCDF4
import numpy as np

from jelly_analysis_node.run_files import LAYOUT
from jelly_sim_node import __version__
from jelly_sim_node.io.output_files import SPACE_MARGIN, free_bytes, no_space

if TYPE_CHECKING:
    from jelly_sim_node.simulation import Frame, Simulation

BLOCK_FRAMES = 64
BLOCK_SECONDS = 2.0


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
        ds.createDimension("y_centre", g.ny)
        ds.createDimension("x_centre", g.nx)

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
        xc.axis, yc.axis = "X", "Y"
        var("agent")[:] = np.arange(sim.n_agents)
        solid = var("solid")
        solid[:] = g.solid.astype(np.int8)
        self.x, self.y, self.theta, self.bell = (var(name) for name in (
            "x", "y", "theta", "bell_phase"))
        grid_kw = {"zlib": True, "complevel": 1, "chunksizes": (1, g.ny, g.nx)}
        self.tracer, self.u, self.v = (var(name, **grid_kw) for name in ("tracer", "u", "v"))
        self.closures = var("bell_closures")
        self.resets = var("wall_resets")
        self.tracer_mean = var("tracer_mean")
        ds.frames_complete = 0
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
        need = SPACE_MARGIN + sum(v.nbytes for f in frames for v in (
            f.x, f.y, f.theta, f.bell_phase, f.tracer, f.u, f.v))
        if free_bytes(self.path.parent) < need:
            raise no_space(self.path)
        try:
            self._write_block(frames, k0, k1)
        except RuntimeError as err:  # netCDF4 reports a full disk as "NetCDF: HDF error"
            if free_bytes(self.path.parent) < need:
                raise no_space(self.path) from err
            raise
        self.ds.frames_complete = k1
        self.n = k1
        self.ds.sync()

    def _write_block(self, frames: list[Frame], k0: int, k1: int) -> None:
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

    def close(self) -> None:
        if not self.ds.isopen():
            return
        try:
            self.flush()
        finally:
            try:
                self.ds.close()
            except RuntimeError as err:
                if free_bytes(self.path.parent) < SPACE_MARGIN:
                    raise no_space(self.path) from err
                raise

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
