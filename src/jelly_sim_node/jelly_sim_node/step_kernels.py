"""Which compiled step runs a call: the serial `stepper.advance` or `stepper.advance_threaded`.

The threaded step shares each stage's chunks out to numba's threads and joins them five
times a step. On an idle machine it wins from `stepper.THREADED_FROM` agents on. When another
process wants a core (the analysis node beside the sim node, a sweep, the camera tracking,
even at a lower priority), every join waits for a thread the scheduler has put aside, and the
threaded step costs several times the serial one. Both give the same bits and a run may be
cut into calls anywhere, so a simulation can switch at every call: `StepKernels` times the
calls, runs the cheaper kernel, and now and then times the other on a few steps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba as nb

from jelly_sim_node.physics import stepper

PROBE_STEPS = 10  # steps a call of the kernel not in use is cut to
PROBE_EVERY_S = 10.0  # wall time between such calls
SMOOTHING = 0.3  # weight of a call's cost in a kernel's running mean
MODES = ("auto", "serial", "threaded")


@dataclass
class KernelCost:
    """A kernel's cost per step [s]: None until timed (its first call, which may compile, is
    not); a running mean over calls in a row, set afresh by a call after the other kernel's
    (the machine's load may have changed since)."""

    kernel: Callable
    per_step: float | None = None
    calls: int = 0

    def record(self, seconds: float, steps: int, in_a_row: bool) -> None:
        self.calls += 1
        if self.calls == 1 or steps <= 0:
            return
        cost = seconds / steps
        self.per_step = SMOOTHING * cost + (1 - SMOOTHING) * self.per_step \
            if in_a_row and self.per_step is not None else cost


@dataclass
class StepKernels:
    """The step kernels a swarm of ``n_agents`` may run and what each costs.

    ``mode``: "auto" (the cheaper, as above), "serial" or "threaded" (that kernel only).
    ``clock`` is injectable (tests)."""

    n_agents: int
    mode: str = "auto"
    clock: Callable[[], float] = time.perf_counter
    costs: dict[str, KernelCost] = field(default_factory=dict)
    _last_probe: float = field(default=float("-inf"))
    _last_run: str = ""

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"step kernel mode {self.mode!r}: one of {', '.join(MODES)}")
        self.costs = {"serial": KernelCost(stepper.advance),
                      "threaded": KernelCost(stepper.advance_threaded)}

    def candidates(self) -> list[str]:
        """The kernels worth running; in "auto" mode the threaded one only from
        THREADED_FROM agents and with more than one numba thread."""
        if self.mode != "auto":
            return [self.mode]
        if self.n_agents >= stepper.THREADED_FROM and nb.get_num_threads() > 1:
            return ["threaded", "serial"]
        return ["serial"]

    def choose(self, n_steps: int) -> tuple[str, int]:
        """The kernel for the next call of up to ``n_steps`` steps, and the steps to give it:
        an untimed kernel first, then the cheaper, the other on PROBE_STEPS every
        PROBE_EVERY_S."""
        names = self.candidates()
        if len(names) == 1:
            return names[0], n_steps
        untimed = [n for n in names if self.costs[n].per_step is None]
        if untimed:
            return untimed[0], min(n_steps, PROBE_STEPS)
        best = min(names, key=lambda n: self.costs[n].per_step)
        now = self.clock()
        if now - self._last_probe >= PROBE_EVERY_S:
            self._last_probe = now
            return next(n for n in names if n != best), min(n_steps, PROBE_STEPS)
        return best, n_steps

    def compile(self, *args) -> None:
        """Compile every candidate kernel: a call of no steps on ``args`` (as `run`'s)."""
        for name in self.candidates():
            self.costs[name].kernel(0, *args)

    def run(self, n_steps: int, *args) -> tuple[int, int]:
        """One call of the chosen kernel on ``args`` (`stepper.advance`'s after n_steps);
        returns its (steps done, pairs needed)."""
        name, steps = self.choose(n_steps)
        cost = self.costs[name]
        t0 = self.clock()
        done, needed = cost.kernel(steps, *args)
        cost.record(self.clock() - t0, done, in_a_row=name == self._last_run)
        self._last_run = name
        return done, needed

    def in_use(self) -> str:
        """The kernel the next full call runs ("serial" or "threaded")."""
        names = self.candidates()
        timed = [n for n in names if self.costs[n].per_step is not None]
        return min(timed, key=lambda n: self.costs[n].per_step) if timed else names[0]
