"""`flow_source`: the flow a config asks for, from the snapshots or the Navier-Stokes solver."""

from __future__ import annotations

from jelly_sim_node.flow.snapshots import SteadyFlow, still_snapshot, uniform_snapshot
from jelly_sim_node.params import Config
from jelly_sim_node.physics.grid import Grid


def flow_source(cfg: Config, grid: Grid):
    """The flow a config asks for: an object with ``moving`` and ``bracket(t)`` -> (a, b),
    two snapshots with a.time <= t <= b.time (equal when steady)."""
    kind = cfg.flow.kind
    if kind == "none":
        return SteadyFlow(still_snapshot(grid))
    if kind == "uniform":
        return SteadyFlow(uniform_snapshot(grid, cfg.flow.uniform_velocity))
    from jelly_sim_node.flow import (
        navier_stokes,  # the solver is only loaded (and compiled) when needed
    )

    return navier_stokes.flow_provider(cfg, grid)
