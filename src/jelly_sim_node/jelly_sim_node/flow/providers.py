"""Flow providers: the water the simulation reads, as `FlowProvider` objects.

A provider has ``moving`` (False when the water is still everywhere, so the step skips its flow
terms) and ``bracket(t) -> (a, b)``: the two `FlowSnapshot` the simulation interpolates between
linearly, with a.time <= t < b.time (a is b when the flow is steady), t in agent time.

- `SteadyFlow`: one snapshot at every time (quiescent water, a uniform current).
- `SolverFlow`: a running `navier_stokes.NavierStokes`, advanced lazily; a snapshot every
  `snapshot_steps` solver steps (about one per second of flow time, or every step when
  dt > 1 s). Agent time 0 is solver time ``flow.spinup``.
- `FileFlow`: the snapshots of a flow file (`flow_file`) replayed; a file written by
  ``jelly-sim flow`` holds every snapshot of the `SolverFlow`, so a run replays the same flow
  without solving again.

`sources.flow_source` builds the one a config asks for.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np

from jelly_sim_node.flow.snapshots import FlowSnapshot

if TYPE_CHECKING:  # for the annotations only: this module runs without the solver loaded
    from jelly_sim_node.flow.navier_stokes import NavierStokes

SNAPSHOT_INTERVAL = 1.0  # s: the flow time between agent snapshots (at least one solver step)


class FlowProvider(Protocol):
    """What the simulation reads the water from (see the module docstring)."""

    moving: bool

    def bracket(self, t: float) -> tuple[FlowSnapshot, FlowSnapshot]: ...


class SteadyFlow:
    """A flow that does not change: the same snapshot at every time."""

    def __init__(self, snapshot: FlowSnapshot):
        self.snapshot = snapshot
        self.moving = bool(np.any(snapshot.u) or np.any(snapshot.v))

    def bracket(self, t: float) -> tuple[FlowSnapshot, FlowSnapshot]:
        return self.snapshot, self.snapshot


def snapshot_steps(dt: float, interval: float = SNAPSHOT_INTERVAL) -> int:
    """Solver steps between agent snapshots: about ``interval`` of flow time, at least 1."""
    return max(1, round(interval / dt))


class SolverFlow:
    """Flow for the agents from a running solver: ``bracket(t)`` advances it lazily.

    Spins up ``spinup`` seconds of solver time on construction; agent time t is solver time
    ``spinup + t``. Snapshots come every ``every`` solver steps (`snapshot_steps`). Calls must
    come with non-decreasing t (the solver only goes forward). ``callback(solver)`` runs after
    every solver step (progress bars)."""

    moving = True

    def __init__(self, solver: NavierStokes, spinup: float = 0.0,
                 callback: Callable[[NavierStokes], None] | None = None):
        self.solver = solver
        self.spinup = float(spinup)
        self.callback = callback
        if self.spinup > 0:
            solver.advance(self.spinup, callback)
        self.time_offset = solver.time
        self.every = snapshot_steps(solver.dt)
        self.first = solver.snapshot(self.time_offset)
        self._a = self.first
        self._b: FlowSnapshot | None = None

    def next_snapshot(self) -> FlowSnapshot:
        """Advance ``every`` solver steps and return the new snapshot (agent time)."""
        for _ in range(self.every):
            self.solver.step()
            if self.callback is not None:
                self.callback(self.solver)
        return self.solver.snapshot(self.time_offset)

    def bracket(self, t: float) -> tuple[FlowSnapshot, FlowSnapshot]:
        if t < self._a.time - 1e-9:
            raise ValueError(f"flow asked for t = {t} s after t = {self._a.time} s: the solver "
                             "only advances (use a new provider to restart)")
        if self._b is None:
            self._b = self.next_snapshot()
        while self._b.time <= t:  # a.time <= t < b.time, so a stepper can go on to b
            self._a, self._b = self._b, self.next_snapshot()
        return self._a, self._b


class FileFlow:
    """Flow for the agents from the snapshots of a flow file (`flow_file.read_flow_netcdf`).

    The file's ``time`` is agent time (seconds after the spin-up). One frame: a steady flow.
    Several frames: replayed with linear interpolation in time; before the first frame the
    first is held, after the last frame the last is held (a spun-up flow continues steady)."""

    def __init__(self, snapshots: list[FlowSnapshot]):
        if not snapshots:
            raise ValueError("flow file holds no frames")
        self.snapshots = snapshots
        self.times = np.array([s.time for s in snapshots])
        self.moving = any(bool(np.any(s.u) or np.any(s.v)) for s in snapshots)

    def bracket(self, t: float) -> tuple[FlowSnapshot, FlowSnapshot]:
        # the same pairs as SolverFlow: a.time <= t < b.time
        if t < self.times[0]:
            return self.snapshots[0], self.snapshots[0]
        k = int(np.searchsorted(self.times, t, side="right"))
        if k >= len(self.snapshots):
            return self.snapshots[-1], self.snapshots[-1]
        return self.snapshots[k - 1], self.snapshots[k]
