"""Pictures of a run: the swarm over the tracer field.

``tank`` is anything with ``size`` [m] and ``solid`` (ny, nx), such as the analysis'
`TankGeometry` or the simulation's grid; ``frame`` anything with ``time``, ``x``, ``y``,
``theta`` and ``tracer``, such as a simulation frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jelly_analysis_node.figures.canvas import new_figure, save_figure

DPI = 120  # [dots per inch]


def swarm_snapshot(path: str | Path, tank, frame, title: str = "", dpi: float = DPI) -> Path:
    """PNG of agents (dots with heading ticks) over phi, walls in grey, at ``frame.time``."""
    fig = new_figure(7, 6, layout="tight")
    ax = fig.subplots()
    extent = (0, tank.size, 0, tank.size)
    tracer = np.ma.masked_where(tank.solid, frame.tracer)
    vmax = max(float(tracer.max()) if tracer.count() else 0.0, 1e-6)
    im = ax.imshow(tracer, origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=vmax)
    walls = np.ma.masked_where(~tank.solid, np.ones_like(frame.tracer))
    ax.imshow(walls, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6)
    ax.scatter(frame.x, frame.y, s=3, c="white", edgecolors="black", linewidths=0.3)
    tick = 0.012 * tank.size
    ax.quiver(frame.x, frame.y, np.cos(frame.theta) * tick, np.sin(frame.theta) * tick,
              angles="xy", scale_units="xy", scale=1, width=0.002, color="black")
    fig.colorbar(im, ax=ax, label="tracer phi")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"t = {frame.time:.1f} s, N = {frame.x.size}")
    ax.set_aspect("equal")
    return save_figure(fig, path, dpi)
