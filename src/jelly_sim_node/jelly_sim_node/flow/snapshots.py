"""Flow fields as agents and the tracer see them: snapshots on the MAC grid.

A `FlowSnapshot` holds the face velocities at one instant and the centre fields derived from
them (vorticity C and grad |C|); `uniform_snapshot` and `still_snapshot` build the prescribed
ones. Flow providers (`providers`) hand the simulation the two snapshots that bracket its time t,
and it interpolates linearly in time between them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jelly_sim_node.physics.grid import Grid, gradient


@dataclass
class FlowSnapshot:
    """Velocity on MAC faces at ``time`` and derived centre fields.

    u: (ny, nx+1) [m/s], v: (ny+1, nx) [m/s]; vorticity, grad_abs_vorticity_x/y: (ny, nx)
    [1/s] and [1/(m s)]."""

    time: float
    u: np.ndarray
    v: np.ndarray
    vorticity: np.ndarray = field(init=False)
    abs_vorticity: np.ndarray = field(init=False)
    grad_abs_vorticity_x: np.ndarray = field(init=False)
    grad_abs_vorticity_y: np.ndarray = field(init=False)

    def derive(self, grid: Grid, no_slip: bool = True) -> FlowSnapshot:
        """Compute the centre fields; ``no_slip`` treats walls as no-slip lines (solved flows),
        else as free-slip (a prescribed uniform current has no wall shear)."""
        self.vorticity = centre_vorticity(self.u, self.v, grid.dx,
                                          grid.solid if no_slip else None)
        self.abs_vorticity = np.abs(self.vorticity)
        self.grad_abs_vorticity_x = np.zeros_like(self.vorticity)
        self.grad_abs_vorticity_y = np.zeros_like(self.vorticity)
        gradient(self.abs_vorticity, grid.stencil, self.grad_abs_vorticity_x,
                 self.grad_abs_vorticity_y, 0, grid.ny)
        return self

    def centre_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Face velocities averaged to cell centres, (ny, nx) each."""
        return 0.5 * (self.u[:, :-1] + self.u[:, 1:]), 0.5 * (self.v[:-1, :] + self.v[1:, :])


def centre_vorticity(u: np.ndarray, v: np.ndarray, dx: float,
                     solid: np.ndarray | None = None) -> np.ndarray:
    """C = dv/dx - du/dy at cell centres: the natural corner values, averaged over each cell's
    four corners. Velocities inside walls are zero. With ``solid`` given, walls are no-slip
    lines: a difference across a wall face uses the ghost 2 U_w - u, so it doubles (without
    it, cells next to a wall would see ~70% of their shear; with it, within 2% on Poiseuille
    flow), and differences between two solid faces are zero."""
    ny, nx = u.shape[0], v.shape[1]
    up = np.zeros((ny + 2, nx + 1))
    up[1:-1] = u
    vp = np.zeros((ny + 1, nx + 2))
    vp[:, 1:-1] = v
    du = up[1:] - up[:-1]  # (ny+1, nx+1), across horizontal corner lines
    dv = vp[:, 1:] - vp[:, :-1]
    if solid is not None:
        u_in = np.ones((ny + 2, nx + 1), dtype=bool)  # u faces inside walls (ghost rows too)
        u_in[1:-1, 1:-1] = solid[:, 1:] & solid[:, :-1]
        u_in[1:-1, [0, -1]] = solid[:, [0, -1]]
        v_in = np.ones((ny + 1, nx + 2), dtype=bool)
        v_in[1:-1, 1:-1] = solid[1:, :] & solid[:-1, :]
        v_in[[0, -1], 1:-1] = solid[[0, -1], :]
        du = np.where(u_in[1:] ^ u_in[:-1], 2 * du, np.where(u_in[1:] & u_in[:-1], 0.0, du))
        dv = np.where(v_in[:, 1:] ^ v_in[:, :-1], 2 * dv,
                      np.where(v_in[:, 1:] & v_in[:, :-1], 0.0, dv))
    corner = (dv - du) / dx  # (ny+1, nx+1)
    return 0.25 * (corner[:-1, :-1] + corner[1:, :-1] + corner[:-1, 1:] + corner[1:, 1:])


def uniform_snapshot(grid: Grid, velocity: tuple[float, float], time: float = 0.0) -> FlowSnapshot:
    """A spatially uniform current (for tests and idealised runs). Faces that touch a solid
    cell carry no normal velocity, so walls stay impermeable to water and tracer."""
    solid = grid.solid
    u = np.full((grid.ny, grid.nx + 1), float(velocity[0]))
    v = np.full((grid.ny + 1, grid.nx), float(velocity[1]))
    u[:, 1:-1][solid[:, 1:] | solid[:, :-1]] = 0.0
    u[:, [0, -1]] = 0.0
    v[1:-1, :][solid[1:, :] | solid[:-1, :]] = 0.0
    v[[0, -1], :] = 0.0
    return FlowSnapshot(time, u, v).derive(grid, no_slip=False)


def still_snapshot(grid: Grid, time: float = 0.0) -> FlowSnapshot:
    return uniform_snapshot(grid, (0.0, 0.0), time)
