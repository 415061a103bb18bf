"""Flow files: the NetCDF layout of a flow computed by ``jelly-sim flow``, its writer and reader.

Dimensions time (unlimited), y, x (cell centres), y_face, x_face (cell edges).

Variables: time [s, agent time = solver time - spinup], solver_time [s since rest];
x_centre (x), y_centre (y), x_face (x_face), y_face (y_face) [m]; solid (y, x) the solid cell
mask; u, v (time, y, x) the velocity averaged to cell centres [m/s], vorticity (time, y, x)
[1/s] and optionally pressure (time, y, x) [Pa, relative to its fluid mean], these four in
float32 for inspection; u_face (time, y, x_face), v_face (time, y_face, x) [m/s], the solver's
MAC face velocities in float64: what `read_flow_netcdf` gives back, so a replay
(`providers.FileFlow`) sees the solver's snapshots bit for bit.

Attributes: config (the full config as JSON), code_version, tank_size, tank_cells, dx, spinup
(the solver time of agent time 0), solver_dt.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import numpy as np

from jelly_sim_node import __version__
from jelly_sim_node.flow.snapshots import FlowSnapshot
from jelly_sim_node.params import Config
from jelly_sim_node.physics.grid import Grid


class FlowWriter:
    """Appends flow frames to a NetCDF flow file (the layout above) as they are computed."""

    def __init__(self, path: str | Path, cfg: Config, grid: Grid, *, spinup: float | None = None,
                 pressure: bool = False, solver_dt: float | None = None):
        import netCDF4  # loaded only when a flow file is written or read

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.spinup = cfg.flow.spinup if spinup is None else float(spinup)
        self.frames = 0
        ny, nx = grid.ny, grid.nx
        ds = self.ds = netCDF4.Dataset(self.path, "w", format="NETCDF4")
        ds.title = "jelly-twin Navier-Stokes tank flow"
        ds.Conventions = "CF-1.8"
        ds.config = cfg.to_json()
        ds.code_version = __version__
        ds.tank_size = grid.size
        ds.tank_cells = grid.cells
        ds.dx = grid.dx
        ds.spinup = self.spinup
        if solver_dt is not None:
            ds.solver_dt = float(solver_dt)
        ds.createDimension("time", None)
        ds.createDimension("y", ny)
        ds.createDimension("x", nx)
        ds.createDimension("y_face", ny + 1)
        ds.createDimension("x_face", nx + 1)

        def var(name, dims, units, long_name, dtype="f8"):
            v = ds.createVariable(name, dtype, dims, zlib=True, complevel=4, shuffle=True)
            v.units = units
            v.long_name = long_name
            return v

        var("time", ("time",), "s", "time after the flow spin-up (agent time)")
        var("solver_time", ("time",), "s", "time since the flow started from rest")
        var("x_centre", ("x",), "m", "x of cell centres")[:] = grid.x_centres
        var("y_centre", ("y",), "m", "y of cell centres")[:] = grid.y_centres
        edges_x, edges_y = np.arange(nx + 1) * grid.dx, np.arange(ny + 1) * grid.dx
        var("x_face", ("x_face",), "m", "x of cell edges (u faces)")[:] = edges_x
        var("y_face", ("y_face",), "m", "y of cell edges (v faces)")[:] = edges_y
        var("solid", ("y", "x"), "1", "solid cell mask", "i1")[:] = grid.solid.astype(np.int8)
        centre = ("time", "y", "x")
        for name, long_name, units in (("u", "eastward velocity at cell centres", "m/s"),
                                       ("v", "northward velocity at cell centres", "m/s"),
                                       ("vorticity", "vorticity dv/dx - du/dy", "1/s")):
            var(name, centre, units, long_name, "f4").coordinates = "y_centre x_centre"
        var("u_face", ("time", "y", "x_face"), "m/s", "u on west cell faces (MAC)")
        var("v_face", ("time", "y_face", "x"), "m/s", "v on south cell faces (MAC)")
        if pressure:
            var("pressure", centre, "Pa", "pressure relative to its fluid mean",
                "f4").coordinates = "y_centre x_centre"

    def append(self, snap: FlowSnapshot, pressure: np.ndarray | None = None) -> None:
        """Write ``snap`` (agent time) as the next frame, with ``pressure`` (ny, nx) [Pa] if the
        file has a pressure variable."""
        ds, k = self.ds, self.frames
        uc, vc = snap.centre_velocity()
        ds["time"][k] = snap.time
        ds["solver_time"][k] = snap.time + self.spinup
        ds["u"][k] = uc
        ds["v"][k] = vc
        ds["vorticity"][k] = snap.vorticity
        ds["u_face"][k] = snap.u
        ds["v_face"][k] = snap.v
        if pressure is not None and "pressure" in ds.variables:
            ds["pressure"][k] = pressure
        self.frames += 1

    def close(self) -> None:
        self.ds.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_flow_netcdf(path: str | Path, cfg: Config, grid: Grid,
                      snapshots: list[FlowSnapshot], *, spinup: float | None = None,
                      pressure: list[np.ndarray] | None = None,
                      solver_dt: float | None = None) -> Path:
    """Write ``snapshots`` (agent time) to a flow file at ``path`` in one go, with
    ``pressure[k]`` (ny, nx) [Pa] per frame if given; ``spinup`` defaults to ``flow.spinup``."""
    with FlowWriter(path, cfg, grid, spinup=spinup, pressure=pressure is not None,
                    solver_dt=solver_dt) as writer:
        for k, snap in enumerate(snapshots):
            writer.append(snap, None if pressure is None else pressure[k])
    return Path(path)


@dataclass
class FlowRecord:
    """A flow file read back: frames of face velocities on the file's grid."""

    times: np.ndarray  # (k,) [s] agent time
    u_face: np.ndarray  # (k, ny, nx+1) [m/s]
    v_face: np.ndarray  # (k, ny+1, nx) [m/s]
    solid: np.ndarray  # (ny, nx) bool
    size: float
    cells: int
    config: dict
    attrs: dict

    def check_grid(self, grid: Grid, name: str = "flow file") -> None:
        """Raise ValueError naming the mismatch if the file was not computed on ``grid``."""
        problems = []
        if not math.isclose(self.size, grid.size, rel_tol=1e-9):
            problems.append(f"tank.size = {self.size:g} m in the file, {grid.size:g} m in "
                            "the config")
        if self.cells != grid.cells:
            problems.append(f"tank.cells = {self.cells} in the file, {grid.cells} in the config")
        elif not np.array_equal(self.solid, grid.solid):
            problems.append(f"the solid mask differs in {int((self.solid != grid.solid).sum())}"
                            " cells (tank.obstacles)")
        if problems:
            raise ValueError(f"{name} does not match the tank: " + "; ".join(problems))

    def snapshots(self, grid: Grid) -> list[FlowSnapshot]:
        """The frames as derived `FlowSnapshot` on ``grid`` (agent time)."""
        return [FlowSnapshot(float(t), self.u_face[k].copy(), self.v_face[k].copy()).derive(grid)
                for k, t in enumerate(self.times)]


def read_flow_netcdf(path: str | Path) -> FlowRecord:
    """Read a flow file (written by `FlowWriter` or `write_flow_netcdf`)."""
    import netCDF4

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"flow file {path} does not exist (write one with `jelly-sim "
                                "flow CONFIG --out FILE`)")
    with netCDF4.Dataset(path) as ds:
        for name in ("time", "u_face", "v_face", "solid"):
            if name not in ds.variables:
                raise ValueError(f"{path} is not a jelly-sim flow file (no variable '{name}')")
        attrs = {k: ds.getncattr(k) for k in ds.ncattrs()}
        times = np.asarray(ds["time"][:], dtype=float)
        u_face = np.asarray(ds["u_face"][:], dtype=float)
        v_face = np.asarray(ds["v_face"][:], dtype=float)
        solid = np.asarray(ds["solid"][:]).astype(bool)
    config = json.loads(attrs["config"]) if "config" in attrs else {}
    cells = int(attrs.get("tank_cells", solid.shape[0]))
    size = float(attrs.get("tank_size", config.get("tank", {}).get("size", math.nan)))
    return FlowRecord(times, u_face, v_face, solid, size, cells, config, attrs)
