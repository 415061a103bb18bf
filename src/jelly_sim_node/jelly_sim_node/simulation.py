"""`Simulation`: the model state and the only time loop, with writers and callbacks on schedules.

`Simulation.advance(n)` is the physics (compiled, physics/stepper.py); `Simulation.run_until(t)`
and `Simulation.run(duration)` are the loop: they advance to the next time any schedule is due
and fire what is due there. NetCDF and rerun output, the progress bar and ROS publishing plug
in as writers and callbacks (`add_writer`, `add_callback`), each with its own schedule
(`TimeInterval`, `IterationInterval`); none lives inside the loop.
"""

from __future__ import annotations

import math
import os
import time as wall_clock
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol, Self

import numpy as np

from jelly_sim_node.flow.sources import flow_source
from jelly_sim_node.params import Config, ConfigError
from jelly_sim_node.physics import kernel_cache, model, stepper
from jelly_sim_node.physics.grid import Grid, gradient
from jelly_sim_node.physics.neighbors import NeighborList
from jelly_sim_node.step_kernels import StepKernels

#: Config sections a running simulation can take over (`Simulation.update_config`): the model
#: coefficients. Every other section (agents, tank, run, flow, output) shapes the state, the grid
#: or the flow and needs a new `Simulation`.
LIVE_SECTIONS = ("bell", "swimming", "repulsion", "noise", "counter_current", "turbulence",
                 "signaling", "walls", "tracer")


#: Share of the available memory (MemAvailable) a simulation may plan to take.
MEMORY_FRACTION = 0.8


class SimulationError(RuntimeError):
    """The state became invalid (NaN/inf); what was written before stays written."""


def available_memory() -> int | None:
    """Bytes the kernel reports as available (/proc/meminfo MemAvailable, else the free
    physical pages), None where neither is known."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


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


class Writer(Protocol):
    def write(self, frame: Frame) -> None: ...


Callback = Callable[["Simulation"], None]


@dataclass(frozen=True)
class TimeInterval:
    """Due at t = 0 and every ``interval`` s of simulated time (a whole number of run.dt)."""

    interval: float

    def steps(self, dt: float, name: str) -> int:
        return _steps_per(self.interval, dt, name)


@dataclass(frozen=True)
class IterationInterval:
    """Due at t = 0 and every ``interval`` steps."""

    interval: int

    def steps(self, dt: float, name: str) -> int:
        if int(self.interval) != self.interval or self.interval < 1:
            raise ValueError(f"{name} = {self.interval} steps must be a whole number >= 1")
        return int(self.interval)


Schedule = TimeInterval | IterationInterval


@dataclass(eq=False)
class Scheduled:
    """A writer or a callback with its schedule, as `Simulation.writers` and `.callbacks` hold
    them."""

    action: Any  # a `Writer` or a `Callback`
    schedule: Schedule
    steps: int  # the schedule's interval in steps of run.dt
    last_step: int = -1  # the step it last fired at; -1: not yet in this episode

    def due(self, step: int) -> bool:
        return step % self.steps == 0 and step != self.last_step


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
        #: Writers and callbacks by name, each fired in this order when its schedule is due.
        self.writers: dict[str, Scheduled] = {}
        self.callbacks: dict[str, Scheduled] = {}
        self.output_schedule = TimeInterval(cfg.output.interval)
        self._nan_check = Scheduled(self.check_finite, self.output_schedule,
                                    self.output_schedule.steps(self.dt, "output.interval"))
        self.reset()

    def reset(self, state: np.ndarray | None = None) -> None:
        """Back to t = 0 with a fresh random state (or the given (5, N) agent state), phi = 0,
        and the flow from its start (a flow passed to the constructor is kept as it is).
        Writers and callbacks stay and fire again at the new t = 0.

        Raises ConfigError, before allocating, if the memory the agents need
        (`stepper.memory_estimate`) exceeds MEMORY_FRACTION of the available memory; the
        current state is then kept."""
        g = self.grid
        n = self.cfg.agents.n if state is None else state.shape[-1]
        need, free = stepper.memory_estimate(n, g, self.coefficients), available_memory()
        if free is not None and need > MEMORY_FRACTION * free:
            raise ConfigError(f"agents.n = {n} on a {g.nx} x {g.ny} grid needs about "
                              f"{need / 2**30:.3g} GiB, more than this machine can hold "
                              f"({MEMORY_FRACTION:.0%} of {free / 2**30:.3g} GiB available);"
                              " use fewer agents or a larger machine")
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
        self.step_kernels = StepKernels(self.n_agents)
        self.step_count = 0
        self.counters = np.zeros(3, np.int64)
        for entry in (self._nan_check, *self.writers.values(), *self.callbacks.values()):
            entry.last_step = -1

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
        """Advance agents and tracer by ``n_steps`` steps of dt (the flow, if any, along); the
        physics alone: writers and callbacks are left to `run_until`."""
        done = 0
        while done < n_steps:
            a, b = self.flow.bracket(self.time)
            chunk = n_steps - done
            if b.time > a.time:  # do not step past the later snapshot
                chunk = max(1, min(chunk, math.ceil((b.time - self.time) / self.dt - 1e-9)))
            self._advance_compiled(chunk, a, b)
            done += chunk

    def compile(self) -> Self:
        """Compile the step kernels now rather than in the first `advance` (numba compiles on
        first use, tens of seconds on a fresh install), e.g. before opening output files."""
        a, b = self.flow.bracket(self.time)
        self.step_kernels.compile(*self._step_arguments(stepper.flow_pair(self.flow.moving,
                                                                          a, b)))
        return self

    def _step_arguments(self, flow) -> tuple:
        """The step kernels' arguments after their step count."""
        state = stepper.plain_tuples(self.coefficients, self.tank, self.swarm, self.fields,
                                     flow, self.neighbors, self.scratch)
        return (self.dt, self.time, self.step_count, *state, self.counters)

    def _advance_compiled(self, n_steps: int, a, b) -> None:
        flow = stepper.flow_pair(self.flow.moving, a, b)
        done = 0
        while done < n_steps:
            steps, needed = self.step_kernels.run(n_steps - done, *self._step_arguments(flow))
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

    # -- the loop ---------------------------------------------------------------------------
    def add_writer(self, writer: Writer, schedule: Schedule | None = None,
                   name: str | None = None) -> None:
        """Call ``writer.write(frame)`` on ``schedule`` (default every ``output.interval``)
        in every later `run_until` and `run`. ``name`` (default the writer's class name)
        keys `writers`: a writer added under a name already there replaces it (in its
        place in the order).

        Raises ValueError, naming it, if the schedule is not a whole number of steps."""
        name = name or type(writer).__name__
        self._add(self.writers, name, writer, schedule, f"writer {name!r}")

    def add_callback(self, callback: Callback, schedule: Schedule | None = None,
                     name: str | None = None) -> None:
        """Call ``callback(simulation)`` on ``schedule`` (default every ``output.interval``)
        in every later `run_until` and `run`. ``name`` (default the function's name) keys
        `callbacks`: a callback added under a name already there replaces it (in its place
        in the order).

        Raises ValueError, naming it, if the schedule is not a whole number of steps."""
        name = name or getattr(callback, "__name__", type(callback).__name__)
        self._add(self.callbacks, name, callback, schedule, f"callback {name!r}")

    def _add(self, entries: dict[str, Scheduled], name: str, action: Any,
             schedule: Schedule | None, what: str) -> None:
        schedule = self.output_schedule if schedule is None else schedule
        entry = Scheduled(action, schedule, schedule.steps(self.dt, f"the interval of {what}"))
        if name in entries:  # not fired again at a time the one replaced was
            entry.last_step = entries[name].last_step
        entries[name] = entry

    def run_until(self, time: float, wall_time_limit: float | None = None) -> None:
        """Advance to simulated ``time`` [s] (rounded to a whole step; `math.inf`: on until
        the wall-time limit), firing every writer and callback whose schedule is due on the
        way. With ``wall_time_limit`` [s] it returns early, at the first due time after that
        much wall time. In order::

            if at t = 0: fire what is due (the start of an episode: everything)
            while time < the end (and within the wall-time limit):
                advance to the next time any schedule is due (or the end)
                at each due time, in this order:
                    the NaN check (every output.interval): SimulationError if any agent
                        or the tracer is not finite
                    each due writer, in the order added: writer.write(frame)
                    each due callback, in the order added: callback(simulation)

        A schedule is due at every multiple of its interval in the episode's time (t = 0
        after construction or `reset`), once. The bits do not depend on how a run is cut
        into calls."""
        if math.isinf(time) and wall_time_limit is None:
            raise ValueError("run_until(inf) needs a wall_time_limit")
        end = None if math.isinf(time) else round(time / self.dt)
        self._loop(end, wall_time_limit, list(self.writers.values()),
                   list(self.callbacks.values()))

    def run(self, duration: float | None = None, writers: Iterable[Writer] = (),
            callbacks: Iterable[Callback] = ()) -> None:
        """`run_until` ``duration`` s later (default ``run.duration``; rounded to a whole
        step), with ``writers`` and ``callbacks`` too, for this call only, after those added:
        a writer's ``write(frame)`` and a callback at t = 0 (if the run starts there) and at
        every multiple of ``output.interval``.

        On a non-finite state the run stops with `SimulationError` after the last good frame
        was written."""
        duration = self.cfg.run.duration if duration is None else duration
        end = self.step_count + round(duration / self.dt)
        every = self._nan_check.steps
        self._loop(end, None,
                   [*self.writers.values(),
                    *(Scheduled(w, self.output_schedule, every) for w in writers)],
                   [*self.callbacks.values(),
                    *(Scheduled(c, self.output_schedule, every) for c in callbacks)])

    def _loop(self, end: int | None, wall_time_limit: float | None,
              writers: list[Scheduled], callbacks: list[Scheduled]) -> None:
        deadline = math.inf if wall_time_limit is None else (
            wall_clock.monotonic() + wall_time_limit)
        entries = [self._nan_check, *writers, *callbacks]
        if self.step_count == 0:
            self._fire(writers, callbacks)
        while end is None or self.step_count < end:
            step = self.step_count
            due = min((step // e.steps + 1) * e.steps for e in entries)
            self.advance((due if end is None else min(due, end)) - step)
            self._fire(writers, callbacks)
            if wall_clock.monotonic() >= deadline:
                break

    def _fire(self, writers: list[Scheduled], callbacks: list[Scheduled]) -> None:
        step = self.step_count
        if self._nan_check.due(step):
            self._nan_check.last_step = step
            self.check_finite()
        due = [w for w in writers if w.due(step)]
        if due:
            frame = self.frame()
            for w in due:
                w.last_step = step
                w.action.write(frame)
        for c in callbacks:
            if c.due(step):
                c.last_step = step
                c.action(self)


def _steps_per(interval: float, dt: float, name: str) -> int:
    steps = round(interval / dt)
    if steps < 1 or abs(steps * dt - interval) > 1e-9 * max(1.0, interval):
        raise ValueError(f"{name} = {interval} s must be a whole number of run.dt = {dt} s")
    return steps
