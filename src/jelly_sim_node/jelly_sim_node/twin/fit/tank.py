"""The observed tank and swarm as the simulator's: tank edge and wall cells, the number of
animals, the initial box and the recording's span (issue item "Tank and swarm").

Coordinates. The tracks are in tank metres, the walls at 0 and L (the calibration's tank
size). The simulator's tank has a ring of solid cells inside its edge, so the twin's tank is
L + 2 dx across and the animals' positions are shifted by dx into it ("twin coordinates"):
the solid faces then stand where the real walls are.

Wall cells. In the simulator an agent turns away from a wall when a solid cell is among the
four cell centres nearest to it, which is within dx/2 of the solid face (MODEL.md, wall
turning). So the cell edge is the wall-turning onset distance d* times two, rounded so that
L is a whole number of cells: the twin turns where the animals do. The grid also carries
the tracer; a tank of fewer than ``MIN_FLUID_CELLS`` fluid cells across is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from jelly_analysis_node.statistics import TankGeometry
from jelly_analysis_node.tracking.tracks import Tracks

#: Cells across the fine grid whose solid faces stand at the walls, for the estimators that
#: measure distances to them before the twin's grid is known.
MEASUREMENT_CELLS = 300
#: Fewest fluid cells across the twin's tank (the tracer needs a grid).
MIN_FLUID_CELLS = 4
#: Largest tank.cells the config accepts (params: tank.cells).
MAX_CELLS = 2049
#: Quantiles of the first frame's positions that span the initial box (robust to a stray
#: detection).
INIT_BOX_QUANTILES = (0.01, 0.99)


class FitError(ValueError):
    """Tracks or options a fit cannot use; the message names the problem."""


@dataclass(frozen=True)
class TwinTank:
    """The observed tank and swarm, as config values and as the geometry of twin coordinates.

    ``inner_size`` L is the tank between its walls [m]; ``cell`` dx the twin's grid spacing and
    wall width [m]; N is the median number of animals seen per frame."""

    inner_size: float  # L [m]
    cell: float  # dx [m]
    cells: int  # across the twin's tank, the wall ring included
    animals: int  # N: median per frame
    animals_range: tuple[int, int]  # fewest and most seen in a frame
    init_box: float  # [m] the first frame's extent
    duration: float  # [s] of the recording
    fps: float
    cell_rule: str  # how dx was chosen

    @property
    def size(self) -> float:
        """The twin's tank edge L + 2 dx [m] (tank.size)."""
        return self.cells * self.cell

    def geometry(self) -> TankGeometry:
        return TankGeometry.walled(self.size, self.cells)

    def to_twin(self, tracks: Tracks) -> Tracks:
        """``tracks`` (tank metres) in twin coordinates."""
        return shifted(tracks, self.cell)

    def config_updates(self) -> dict[str, float | int]:
        return {"tank.size": self.size, "tank.cells": self.cells, "agents.n": self.animals,
                "agents.init_box": self.init_box, "run.duration": self.duration}


def shifted(tracks: Tracks, offset: float) -> Tracks:
    """A copy of ``tracks`` moved by ``offset`` [m] along x and y."""
    return replace(tracks, positions=tracks.positions + offset)


def measurement_geometry(inner_size: float) -> tuple[TankGeometry, float]:
    """A walled tank with faces at the walls of an L-wide tank, on a fine grid, and the shift
    (its cell edge) that takes tank metres into it."""
    cell = inner_size / MEASUREMENT_CELLS
    return TankGeometry.walled(inner_size + 2 * cell, MEASUREMENT_CELLS + 2), cell


def animals_per_frame(tracks: Tracks) -> np.ndarray:
    """(n_frames,) number of animals observed in each frame."""
    return np.isfinite(tracks.positions[..., 0]).sum(axis=1)


def twin_tank(tracks: Tracks, inner_size: float, onset_distance: float | None,
              fallback_cell: float) -> TwinTank:
    """The twin of the tank that ``tracks`` (tank metres, walls at 0 and ``inner_size``) were
    recorded in. dx = 2 ``onset_distance`` when the wall turning was identified, else
    ``fallback_cell`` (the base config's); either rounded to divide L."""
    if not (inner_size > 0 and math.isfinite(inner_size)):
        raise FitError(f"the tank size must be a positive length, got {inner_size}")
    if onset_distance is not None and onset_distance > 0:
        wanted, rule = 2.0 * onset_distance, (f"2 x the wall-turning onset distance "
                                              f"{onset_distance:.3g} m")
    else:
        wanted, rule = fallback_cell, "the base config's cell (wall turning not identified)"
    fluid = max(MIN_FLUID_CELLS, round(inner_size / wanted))
    if fluid + 2 > MAX_CELLS:
        raise FitError(f"a cell of {wanted:.3g} m gives {fluid + 2} cells across a "
                       f"{inner_size:g} m tank, more than tank.cells allows ({MAX_CELLS})")
    if fluid == MIN_FLUID_CELLS and inner_size / wanted < MIN_FLUID_CELLS - 0.5:
        rule += f", at least {MIN_FLUID_CELLS} fluid cells across"
    cell = inner_size / fluid
    seen = animals_per_frame(tracks)
    observed = seen > 0
    if not observed.any():
        raise FitError(f"{tracks.source}: no animal is observed in any frame")
    first = tracks.positions[np.argmax(observed)]
    first = first[np.isfinite(first[:, 0])]
    lo, hi = np.quantile(first, INIT_BOX_QUANTILES, axis=0)
    box = float(min(np.max(hi - lo), inner_size))
    return TwinTank(inner_size=float(inner_size), cell=cell, cells=fluid + 2,
                    animals=round(float(np.median(seen))),
                    animals_range=(int(seen.min()), int(seen.max())),
                    init_box=max(box, cell), duration=(tracks.n_frames - 1) / float(tracks.fps),
                    fps=float(tracks.fps), cell_rule=rule)
