"""`flow_source`: the flow provider a config asks for (``flow.kind``)."""

from __future__ import annotations

from jelly_sim_node.flow.flow_file import read_flow_netcdf
from jelly_sim_node.flow.providers import FileFlow, FlowProvider, SolverFlow, SteadyFlow
from jelly_sim_node.flow.snapshots import still_snapshot, uniform_snapshot
from jelly_sim_node.params import Config
from jelly_sim_node.physics.grid import Grid


def flow_source(cfg: Config, grid: Grid) -> FlowProvider:
    """The provider of ``flow.kind`` on ``grid`` (see `providers`): none, still water; uniform,
    the current ``flow.uniform_velocity``; navier_stokes, the solver spun up ``flow.spinup``
    seconds; file, the flow file ``flow.file``, which must have been computed on this grid."""
    kind = cfg.flow.kind
    if kind == "none":
        return SteadyFlow(still_snapshot(grid))
    if kind == "uniform":
        return SteadyFlow(uniform_snapshot(grid, cfg.flow.uniform_velocity))
    if kind == "navier_stokes":
        # the solver (scipy's sparse LU) is loaded only when a config solves the flow
        from jelly_sim_node.flow.navier_stokes import NavierStokes

        return SolverFlow(NavierStokes(grid, cfg.flow), cfg.flow.spinup)
    if kind == "file":
        record = read_flow_netcdf(cfg.flow.file)
        record.check_grid(grid, cfg.flow.file)
        return FileFlow(record.snapshots(grid))
    raise ValueError(f"flow.kind = {kind!r} has no flow provider")
