"""The tank grid: geometry, solid mask, and the spatial kernels agents use to read fields.

Conventions (used everywhere):
- The tank spans [0, size] x [0, size] m, origin at the south-west corner, y to the north.
- Cell (j, i) is row j (south to north), column i (west to east); its centre is at
  ((i + 1/2) dx, (j + 1/2) dx). Scalars (tracer, pressure) live at centres.
- MAC faces: ``u[j, i]`` on the west face of cell i, at (i dx, (j + 1/2) dx), shape (ny, nx+1);
  ``v[j, i]`` on the south face of row j, at ((i + 1/2) dx, j dx), shape (ny+1, nx).
- The outer ring of cells is solid wall; obstacles add more solid cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numba as nb
import numpy as np

from jelly_sim_node.params import Config, Segment


@dataclass(frozen=True)
class Grid:
    """Square tank of edge ``size`` [m] with ``cells`` x ``cells`` cells and a solid mask."""

    size: float
    cells: int
    solid: np.ndarray = field(repr=False)  # (ny, nx) bool

    def __post_init__(self) -> None:
        if self.solid.shape != (self.cells, self.cells):
            raise ValueError(f"solid mask shape {self.solid.shape} != ({self.cells}, {self.cells})")
        self.solid.setflags(write=False)

    @classmethod
    def from_config(cls, cfg: Config) -> Grid:
        return cls(cfg.tank.size, cfg.tank.cells, cfg.tank.solid())

    @property
    def nx(self) -> int:
        return self.cells

    @property
    def ny(self) -> int:
        return self.cells

    @property
    def dx(self) -> float:
        """Cell edge [m]: size / cells (the paper's C_phi arithmetic uses this)."""
        return self.size / self.cells

    @property
    def x_centres(self) -> np.ndarray:
        return (np.arange(self.nx) + 0.5) * self.dx

    @property
    def y_centres(self) -> np.ndarray:
        return (np.arange(self.ny) + 0.5) * self.dx

    @cached_property
    def stencil(self) -> np.ndarray:
        """`gradient_stencil` of this geometry (computed once)."""
        return gradient_stencil(self.solid, self.dx)

    @cached_property
    def interior(self) -> np.ndarray:
        """`open_interior` of this geometry (computed once)."""
        return open_interior(self.solid, self.dx)

    @cached_property
    def corner_masks(self) -> np.ndarray:
        """`corner_masks` of this geometry (computed once)."""
        return corner_masks(self.solid)

    @property
    def fluid(self) -> np.ndarray:
        return ~self.solid

    @property
    def fluid_area(self) -> float:
        """Area of the fluid cells [m^2]: the A of J = C_phi N Omega / (2 pi A)."""
        return float(self.fluid.sum()) * self.dx**2

    def cell_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(j, i) of the cells containing the points, clipped to the grid."""
        i = np.clip(np.floor(np.asarray(x) / self.dx).astype(int), 0, self.nx - 1)
        j = np.clip(np.floor(np.asarray(y) / self.dx).astype(int), 0, self.ny - 1)
        return j, i

    def in_solid(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True where a point lies in a solid cell or outside the tank."""
        x, y = np.asarray(x), np.asarray(y)
        outside = (x < 0) | (x >= self.size) | (y < 0) | (y >= self.size) | ~np.isfinite(x + y)
        j, i = self.cell_of(np.where(outside, 0, x), np.where(outside, 0, y))
        return outside | self.solid[j, i]

    def segment_cells(self, seg: Segment) -> np.ndarray:
        """Indices along the wall of the boundary cells whose centre lies in the segment.

        The corner cells are excluded, so a segment never touches two walls."""
        centres = (np.arange(self.cells) + 0.5) * self.dx
        idx = np.nonzero((centres >= seg.start) & (centres <= seg.end))[0]
        idx = idx[(idx > 0) & (idx < self.cells - 1)]
        if idx.size == 0:
            raise ValueError(f"segment {seg.wall} [{seg.start}, {seg.end}] m covers no wall cell "
                             f"(dx = {self.dx:.4g} m)")
        return idx


# -- kernels on plain arrays (numba) ---------------------------------------------------------

# The sampling kernels index with unsigned integers: numba then skips its negative-index
# wrap-around, which was a third of the instructions of the agents' field lookups.
_ONE = np.uintp(1)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _lower_index(f, n):
    """The cell index floor(f) clamped to [0, n - 2], as a float, and the weight
    f - floor(f) (0 or 1 where clamped; a NaN or inf gives index 0 and weight 0). Branch-free,
    so that a loop of it compiles to SIMD (np.floor: numba's math.floor is an int64, which
    AVX2 cannot convert in vectors)."""
    i = np.floor(f)
    inside = (i >= 0.0) & (i < math.inf)
    i = min(i, n - 2.0) if inside else 0.0
    w = min(max(f - i, 0.0), 1.0) if inside else 0.0
    return i, w


@nb.njit(cache=True, error_model="numpy", inline="always")
def corner_weights(x, y, inv_dx, nx, ny):
    """The square of four cell centres around (x, y) and the bilinear weights
    (``inv_dx`` = 1 / dx: a product is a quarter of the cost of a division).

    Returns (i0, j0, wx, wy): the south-west centre is (j0, i0), as floats (`cell_index`
    makes them indices), so that a loop of it over agents compiles to SIMD; corners are
    clamped to the grid so the indices are always valid."""
    i0, wx = _lower_index(x * inv_dx - 0.5, nx)
    j0, wy = _lower_index(y * inv_dx - 0.5, ny)
    return i0, j0, wx, wy


@nb.njit(cache=True, error_model="numpy", inline="always")
def cell_index(i):
    """A float cell index as the unsigned integer the sampling kernels index with (through
    a signed one: x86 converts doubles to signed integers in one instruction, to unsigned
    ones, before AVX-512, in several)."""
    return np.uintp(np.intp(i))


def corner_masks(solid: np.ndarray) -> np.ndarray:
    """For each square of four cell centres, by its south-west centre (j0, i0), which corners
    are solid: bit 0 SW, 1 SE, 2 NW, 3 NE; (ny - 1, nx - 1) uint8. One lookup per agent
    answers both "is a wall near" and "which fluid corners carry a value"."""
    s = solid.astype(np.uint8)
    return np.ascontiguousarray(s[:-1, :-1] | s[:-1, 1:] << 1 | s[1:, :-1] << 2 | s[1:, 1:] << 3)


@nb.njit(cache=True, error_model="numpy", inline="always")
def fluid_weights(mask, wx, wy):
    """Bilinear weights of the four corners (SW, SE, NW, NE) over the fluid corners only.

    Solid corners (bits of the `corner_masks` entry) carry no value (tracer never lives in
    walls), so their weight is dropped and the rest renormalised; with all four corners solid
    all weights are 0."""
    w00 = (1.0 - wx) * (1.0 - wy)
    w10 = wx * (1.0 - wy)
    w01 = (1.0 - wx) * wy
    w11 = wx * wy
    if mask == 0:
        return w00, w10, w01, w11
    w00 = 0.0 if mask & 1 else w00
    w10 = 0.0 if mask & 2 else w10
    w01 = 0.0 if mask & 4 else w01
    w11 = 0.0 if mask & 8 else w11
    total = w00 + w10 + w01 + w11
    if total <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    inv = 1.0 / total
    return w00 * inv, w10 * inv, w01 * inv, w11 * inv


@nb.njit(cache=True, error_model="numpy", inline="always")
def weighted(field_, i0, j0, w00, w10, w01, w11):
    """Sum of a centre field over the square of corners with the given weights."""
    return (w00 * field_[j0, i0] + w10 * field_[j0, i0 + _ONE]
            + w01 * field_[j0 + _ONE, i0] + w11 * field_[j0 + _ONE, i0 + _ONE])


@nb.njit(cache=True, error_model="numpy", inline="always")
def face_bilinear(face, x, y, inv_dx, offset_x, offset_y):
    """Bilinear interpolation of a MAC face array at (x, y).

    ``offset_x``/``offset_y`` are the positions of face (0, 0) in cells: u has (0, 0.5),
    v has (0.5, 0)."""
    ny, nx = face.shape
    i0, wx = _lower_index(x * inv_dx - offset_x, nx)
    j0, wy = _lower_index(y * inv_dx - offset_y, ny)
    return weighted(face, cell_index(i0), cell_index(j0), (1.0 - wx) * (1.0 - wy),
                    wx * (1.0 - wy), (1.0 - wx) * wy, wx * wy)


def gradient_stencil(solid: np.ndarray, dx: float) -> np.ndarray:
    """Coefficients of the centre gradient, (6, ny, nx): rows [x: east, centre, west;
    y: north, centre, south], divided by dx. Central differences, one-sided next to a solid
    cell, zero where both neighbours along an axis are solid, and zero in solid cells."""
    ny, nx = solid.shape
    fluid = ~solid
    pad = np.pad(fluid, 1, constant_values=False)
    east, west = pad[1:-1, 2:], pad[1:-1, :-2]
    north, south = pad[2:, 1:-1], pad[:-2, 1:-1]
    coef = np.zeros((6, ny, nx))
    for (a, b), rows in (((east, west), (0, 1, 2)), ((north, south), (3, 4, 5))):
        both, only_a, only_b = a & b, a & ~b, ~a & b
        coef[rows[0]] = np.where(both, 0.5, np.where(only_a, 1.0, 0.0))
        coef[rows[2]] = np.where(both, -0.5, np.where(only_b, -1.0, 0.0))
        coef[rows[1]] = np.where(only_a, -1.0, np.where(only_b, 1.0, 0.0))
    coef *= fluid / dx
    return coef


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def gradient(field_, stencil, gx, gy, lo, hi):
    """Centre gradient of a centre field with a `gradient_stencil`; writes rows [lo, hi) of
    gx, gy (ny, nx). The outer ring is solid, so only interior cells are visited (ring values
    are 0)."""
    ny, nx = field_.shape
    one = np.uintp(1)
    for row in range(max(lo, 1), min(hi, ny - 1)):
        j = np.uintp(row)  # unsigned: numba adds no negative-index wrap-around to the accesses
        for i in range(1, nx - 1):
            gx[j, i] = (stencil[0, j, i] * field_[j, i + 1] + stencil[1, j, i] * field_[j, i]
                        + stencil[2, j, i] * field_[j, i - 1])
            gy[j, i] = (stencil[3, j, i] * field_[j + one, i] + stencil[4, j, i] * field_[j, i]
                        + stencil[5, j, i] * field_[j - one, i])


def open_interior(solid: np.ndarray, dx: float) -> np.ndarray:
    """[lo, hi): the coordinates whose cell, as `cell_is_solid` finds it (int(x / dx)), is one
    of 1 ... n - 2, to the last bit; an empty interval unless every cell inside the outer ring
    is fluid. A point with both coordinates in it is then in a fluid cell, which
    `in_open_interior` tells without the divisions and the lookup of `cell_is_solid`."""
    n = solid.shape[0]
    if solid.shape[0] != solid.shape[1] or solid[1:-1, 1:-1].any():
        return np.zeros(2)
    return np.array([_first_at_least(1, dx), _first_at_least(n - 1, dx)])


def _first_at_least(k: int, dx: float) -> float:
    """The least double x >= 0 with x / dx >= k (division is monotonic in x)."""
    x = k * dx
    while x > 0.0 and np.nextafter(x, 0.0) / dx >= k:
        x = float(np.nextafter(x, 0.0))
    while x / dx < k:
        x = float(np.nextafter(x, np.inf))
    return x


@nb.njit(cache=True, error_model="numpy", inline="always")
def in_open_interior(x, y, interior):
    """True if (x, y) lies in the square of the grid's `open_interior` (then in a fluid cell);
    branch-free, for SIMD loops. False for NaN."""
    lo, hi = interior[0], interior[1]
    return (lo <= x) & (x < hi) & (lo <= y) & (y < hi)


@nb.njit(cache=True, error_model="numpy", inline="always")
def cell_is_solid(x, y, dx, size, solid):
    """True if (x, y) is in a solid cell or outside the tank."""
    if not (x >= 0.0 and x < size and y >= 0.0 and y < size):  # also catches NaN
        return True
    return solid[int(y / dx), int(x / dx)]


@nb.njit(cache=True, error_model="numpy", inline="always")
def reset_into_fluid(x_old, y_old, x_new, y_new, dx, size, solid):
    """The wall reset f_ext (MODEL.md): a move that would end in a solid cell or outside the
    tank is put back on the fluid side. Slides along the wall when one axis of the move is
    allowed (x first, then y), else stays put. ``(x_old, y_old)`` must be in a fluid cell.
    Returns (x, y, 1 if reset else 0)."""
    if not cell_is_solid(x_new, y_new, dx, size, solid):
        return x_new, y_new, 0
    if not cell_is_solid(x_new, y_old, dx, size, solid):
        return x_new, y_old, 1
    if not cell_is_solid(x_old, y_new, dx, size, solid):
        return x_old, y_new, 1
    return x_old, y_old, 1


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def blend(a, b, w, out):
    """out = (1 - w) a + w b: a field between two snapshots, linear in time."""
    fa = a.ravel()
    fb = b.ravel()
    fo = out.ravel()
    for k in range(fo.shape[0]):
        fo[k] = (1.0 - w) * fa[k] + w * fb[k]
