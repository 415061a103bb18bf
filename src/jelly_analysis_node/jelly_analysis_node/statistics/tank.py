"""The tank a frame's statistics refer to: its edge and its wall cells."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def walled_square(cells: int) -> np.ndarray:
    """(cells, cells) bool: a tank whose outer ring of cells is wall, the simulator's convention
    (``jelly_sim_node.physics.grid``), restated so that the analysis needs no simulator; a test
    checks that the two agree."""
    solid = np.zeros((cells, cells), dtype=bool)
    solid[0, :] = solid[-1, :] = solid[:, 0] = solid[:, -1] = True
    return solid


@dataclass(frozen=True)
class TankGeometry:
    """Square tank of edge ``size`` [m] on a grid of ``solid.shape`` cells.

    Same conventions as ``jelly_sim_node.physics.grid.Grid`` (which can be passed wherever a
    tank is taken): cell (j, i) is row j from the south, column i from the west, its centre at
    ((i + 1/2) dx, (j + 1/2) dx); ``solid`` (ny, nx) is True in wall cells.
    """

    size: float
    solid: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        solid = np.asarray(self.solid, dtype=bool)
        if solid.ndim != 2 or solid.shape[0] != solid.shape[1]:
            raise ValueError(f"solid mask must be square (ny, nx), got shape {solid.shape}")
        if not self.size > 0:
            raise ValueError(f"tank size must be positive, got {self.size}")
        if solid.all():
            raise ValueError("solid mask has no fluid cell")
        object.__setattr__(self, "solid", solid)

    @classmethod
    def walled(cls, size: float, cells: int) -> TankGeometry:
        """A tank whose outer ring of cells is wall, as in the simulation."""
        return cls(float(size), walled_square(cells))

    @property
    def cells(self) -> int:
        return self.solid.shape[1]

    @property
    def dx(self) -> float:
        """Cell edge [m]."""
        return self.size / self.cells

    @property
    def x_centres(self) -> np.ndarray:
        return (np.arange(self.cells) + 0.5) * self.dx

    @property
    def y_centres(self) -> np.ndarray:
        return (np.arange(self.cells) + 0.5) * self.dx
