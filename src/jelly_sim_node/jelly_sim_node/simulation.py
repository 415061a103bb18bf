"""`Simulation`: the model state and the only time loop, with writers on a schedule.

`Simulation.advance(n)` is the physics (compiled, stepper.py); `Simulation.run()` is the loop
that calls writers and callbacks every ``output.interval`` (NetCDF, progress bar, rerun, ROS
publishing all plug in here, none lives inside the loop).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from jelly_sim_node.flow.sources import flow_source
from jelly_sim_node.params import Config
from jelly_sim_node.physics import kernel_cache, model, stepper
from jelly_sim_node.physics.grid import Grid, gradient
from jelly_sim_node.physics.neighbors import NeighborList

#: Config sections a running simulation can take over (`Simulation.update_config`): the model
#: coefficients. Every other section (agents, tank, run, flow, output) shapes the state, the grid
#: or the flow and needs a new `Simulation`.
LIVE_SECTIONS = ("bell", "swimming", "repulsion", "noise", "counter_current", "turbulence",
                 "signaling", "tracer")


class SimulationError(RuntimeError):
    """The state became invalid (NaN/inf); what was written before stays written."""


@dataclass
class Frame:
    """A view of the simulation at one output time (arrays are copies)."""

    time: float
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    bell_phase: np.ndarray
    tracer: np.ndarray  # (ny, nx)
    u: np.ndarray  # (ny, nx), cell centres
    v: np.ndarray
    bell_closures: int
    wall_resets: int


Callback = Callable[["Simulation"], None]


class Simulation:
    """ABP-jellyfish swarm and tracer in a tank, built from a validated `Config`.

    ``seed`` defaults to ``cfg.run.seed``. The initial state is drawn from numpy's SFC64
    generator of the seed; the heading noise is counter-based (Philox4x32-10 keyed by the
    seed: philox.py), a function of the seed, the agent and the step alone. A config and a
    seed give bit-identical output whatever the number of threads and however a run is cut
    into calls. ``flow`` replaces the flow the config asks for (`flow_source`).

    The compiled step's state is held as the stepper's named tuples (stepper.py):
    ``coefficients``, ``tank``, ``swarm``, ``fields``, ``neighbors`` (the Verlet list) and
    ``scratch``; ``counters`` (3,) int64 counts [bell closures, wall resets, list builds].

    Building one starts a run: cached kernels of other source versions unused for a week
    are removed (`kernel_cache.remove_stale`)."""

    def __init__(self, cfg: Config, seed: int | None = None, flow=None):
        kernel_cache.remove_stale()
        self.cfg = cfg
        self.seed = cfg.run.seed if seed is None else int(seed)
        self.grid = Grid.from_config(cfg)
        self._given_flow = flow
        self.dt = cfg.run.dt
        self.coefficients = stepper.coefficients(cfg, self.seed)
        self.tank = stepper.tank(self.grid)
        self.steps_per_output = _steps_per(cfg.output.interval, self.dt, "output.interval")
        self.reset()

    def reset(self, state: np.ndarray | None = None) -> None:
        """Back to t = 0 with a fresh random state (or the given (5, N) agent state), phi = 0,
        and the flow from its start (a flow passed to the constructor is kept as it is)."""
        g = self.grid
        self.flow = self._given_flow if self._given_flow is not None else flow_source(self.cfg, g)
        self.rng = np.random.Generator(np.random.SFC64(self.seed))
        init = model.initial_state(self.cfg, g, self.rng)
        if state is not None:
            if state.ndim != 2 or state.shape[0] != model.N_VARS:
                raise ValueError(f"state must have shape (5, N), got {state.shape}")
            if not np.isfinite(state).all():
                raise ValueError("state holds NaN or inf")
            if g.in_solid(state[model.X], state[model.Y]).any():
                raise ValueError("state puts agents in solid cells or outside the tank")
            init = np.array(state, dtype=np.float64)
        self.swarm, self.fields, self.neighbors, self.scratch = stepper.allocate(
            init, g, self.coefficients)
        self.step_count = 0
        self.counters = np.zeros(3, np.int64)

    def update_config(self, cfg: Config) -> None:
        """Take over new model coefficients (the sections in `LIVE_SECTIONS`) from the next
        step on; the state, the tracer and the random stream carry on.

        Raises ValueError naming the keys if anything outside those sections differs."""
        old, new = self.cfg.flat(), cfg.flat()
        fixed = sorted(k for k in new if new[k] != old[k]
                       and k.split(".")[0] not in LIVE_SECTIONS)
        if fixed:
            raise ValueError(f"{', '.join(fixed)} cannot change in a running simulation "
                             "(build a new Simulation)")
        radius = cfg.repulsion.interaction_radius
        self.cfg = cfg
        self.coefficients = stepper.coefficients(cfg, self.seed)
        self.scratch = stepper.allocate_scratch(self.n_agents, self.grid,
                                                self.coefficients.noise_rows.size)
        if radius != old["repulsion.interaction_radius"]:  # the Verlet list is sized by R_i
            self.neighbors = NeighborList.allocate(self.n_agents, self.grid.size, radius)

    @property
    def time(self) -> float:
        return self.step_count * self.dt

    @property
    def n_agents(self) -> int:
        return self.state.shape[1]

    @property
    def state(self) -> np.ndarray:
        """The agents (5, N), rows `model.X` ... `model.BELL`, in agent order."""
        return self.swarm.agents

    @property
    def tracer(self) -> np.ndarray:
        """phi (ny, nx) at the cell centres."""
        return self.fields.tracer

    @property
    def tracer_gx(self) -> np.ndarray:
        return self.fields.gradient_x

    @property
    def tracer_gy(self) -> np.ndarray:
        return self.fields.gradient_y

    @property
    def params(self) -> np.ndarray:
        """The packed model parameters (`model.pack`)."""
        return self.coefficients.params

    @property
    def affine(self) -> np.ndarray:
        return self.coefficients.affine

    def set_tracer(self, tracer: np.ndarray) -> None:
        """Replace phi (ny, nx); values in solid cells are dropped."""
        if tracer.shape != self.tracer.shape:
            raise ValueError(f"tracer shape {tracer.shape} != grid {self.tracer.shape}")
        self.tracer[:] = np.where(self.grid.solid, 0.0, tracer)
        gradient(self.tracer, self.grid.stencil, self.tracer_gx, self.tracer_gy, 0,
                 self.grid.ny)

    def advance(self, n_steps: int) -> None:
        """Advance agents and tracer by ``n_steps`` steps of dt (the flow, if any, along)."""
        done = 0
        while done < n_steps:
            a, b = self.flow.bracket(self.time)
            chunk = n_steps - done
            if b.time > a.time:  # do not step past the later snapshot
                chunk = max(1, min(chunk, math.ceil((b.time - self.time) / self.dt - 1e-9)))
            self._advance_compiled(chunk, a, b)
            done += chunk

    def _advance_compiled(self, n_steps: int, a, b) -> None:
        advance = stepper.advance_for(self.n_agents)
        flow = stepper.flow_pair(self.flow.moving, a, b)
        done = 0
        while done < n_steps:
            state = stepper.plain_tuples(self.coefficients, self.tank, self.swarm,
                                         self.fields, flow, self.neighbors, self.scratch)
            steps, needed = advance(n_steps - done, self.dt, self.time, self.step_count,
                                    *state, self.counters)
            done += steps
            self.step_count += steps
            if needed:
                self.neighbors = self.neighbors.grow(needed)

    def check_finite(self) -> None:
        if not (np.isfinite(self.state).all() and np.isfinite(self.tracer).all()):
            bad = int((~np.isfinite(self.state)).any(axis=0).sum())
            raise SimulationError(f"non-finite state at t = {self.time:.3f} s "
                                  f"({bad} agents affected)")

    def frame(self) -> Frame:
        s = self.state
        a, b = self.flow.bracket(self.time)
        span = b.time - a.time
        w = 0.0 if span <= 0 else min(max((self.time - a.time) / span, 0.0), 1.0)
        ua, va = a.centre_velocity()
        ub, vb = b.centre_velocity()
        return Frame(self.time, s[model.X].copy(), s[model.Y].copy(), s[model.THETA].copy(),
                     s[model.BELL].copy(), self.tracer.copy(), (1 - w) * ua + w * ub,
                     (1 - w) * va + w * vb, int(self.counters[0]), int(self.counters[1]))

    def run(self, duration: float | None = None, writers: Iterable = (),
            callbacks: Iterable[Callback] = ()) -> None:
        """Run for ``duration`` s (default ``run.duration``), calling every writer's
        ``write(frame)`` and every callback at t = 0 and every ``output.interval``.

        The NaN check is a callback too: on a non-finite state the run stops with
        `SimulationError` after the last good frame was written."""
        duration = self.cfg.run.duration if duration is None else duration
        n_outputs = round(duration / (self.steps_per_output * self.dt))
        writers = list(writers)
        callbacks = list(callbacks)

        def emit():
            self.check_finite()
            frame = self.frame()
            for w in writers:
                w.write(frame)
            for cb in callbacks:
                cb(self)

        if self.step_count == 0:
            emit()
        for _ in range(n_outputs):
            self.advance(self.steps_per_output)
            emit()


def _steps_per(interval: float, dt: float, name: str) -> int:
    steps = round(interval / dt)
    if steps < 1 or abs(steps * dt - interval) > 1e-9 * max(1.0, interval):
        raise ValueError(f"{name} = {interval} s must be a whole number of run.dt = {dt} s")
    return steps
