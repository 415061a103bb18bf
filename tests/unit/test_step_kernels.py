"""The choice of step kernel: the cheaper one runs, the other is timed now and then on a few
steps, and a machine whose load changes is followed (fake kernels on a fake clock)."""

from __future__ import annotations

import pytest

from jelly_sim_node import step_kernels as sk
from jelly_sim_node.physics import stepper


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def kernels_costing(clock: FakeClock, per_step: dict[str, float], log: list) -> sk.StepKernels:
    chooser = sk.StepKernels(stepper.THREADED_FROM, clock=clock)
    for name, cost in chooser.costs.items():
        def kernel(n_steps, *_, name=name):
            clock.now += per_step[name] * n_steps
            log.append((name, n_steps))
            return n_steps, 0
        cost.kernel = kernel
    return chooser


@pytest.fixture(autouse=True)
def two_threads(monkeypatch):
    monkeypatch.setattr(sk.nb, "get_num_threads", lambda: 2)


def test_the_cheaper_kernel_runs_and_the_other_is_timed_every_probe_interval():
    clock, log = FakeClock(), []
    per_step = {"threaded": 5e-3, "serial": 1e-3}  # another process holds a core
    chooser = kernels_costing(clock, per_step, log)
    for _ in range(300):
        chooser.run(50)
    # each kernel's first call (it may compile) is not timed: two short calls each first
    assert log[:4] == [("threaded", sk.PROBE_STEPS)] * 2 + [("serial", sk.PROBE_STEPS)] * 2
    assert chooser.in_use() == "serial"
    probes = [i for i, (name, _) in enumerate(log) if name == "threaded"][2:]
    assert all(log[i][1] == sk.PROBE_STEPS for i in probes)
    wall = clock.now
    assert len(probes) == pytest.approx(wall / sk.PROBE_EVERY_S, abs=2)
    threaded_time = sum(per_step["threaded"] * n for name, n in log if name == "threaded")
    assert threaded_time < 0.1 * wall


def test_a_machine_that_frees_its_cores_gets_the_threaded_kernel_back():
    clock, log = FakeClock(), []
    per_step = {"threaded": 5e-3, "serial": 1e-3}
    chooser = kernels_costing(clock, per_step, log)
    for _ in range(100):
        chooser.run(50)
    assert chooser.in_use() == "serial"
    per_step["threaded"] = 0.5e-3  # the other process ended
    for _ in range(200):
        chooser.run(50)
    assert chooser.in_use() == "threaded"
    assert log[-1] == ("threaded", 50)


def test_below_the_threading_size_or_with_one_thread_only_the_serial_kernel_runs(monkeypatch):
    assert sk.StepKernels(stepper.THREADED_FROM - 1).candidates() == ["serial"]
    assert sk.StepKernels(stepper.THREADED_FROM, mode="threaded").candidates() == ["threaded"]
    monkeypatch.setattr(sk.nb, "get_num_threads", lambda: 1)
    assert sk.StepKernels(stepper.THREADED_FROM).candidates() == ["serial"]
    with pytest.raises(ValueError, match="step kernel mode 'fast': one of auto, serial"):
        sk.StepKernels(10, mode="fast")
