"""Sustained cost of the step: a run of SIMULATED_S seconds from the random start, timed in
windows, as a user's run costs it (the core section times the best short window after a
warm-up instead).

    python benchmarks/bench_sustained.py      # prints and writes benchmarks/sustained.json

For N = 16384 and 131072 on grid 2 (one 90 m tank, crowded) and at grid 2's density (the
tank scaled with sqrt N), on every core: ns per agent-step of each WINDOW_S window (median,
worst, first) and of the first steps in STEP_WINDOW blocks, with what the neighbour search
saw in each window (listed pairs per agent, list builds per step), which tells the cost's
rise after the start from its causes; and N = 1024 on one core, the reference of the target
(131072 on both cores within 1.5x of it); and N = 16384 beside one busy process of its own,
for each step kernel (`under_load`). `run()` returns the figures as a dict.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", str(os.cpu_count() or 1))

import numba
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_benchmarks import fixed_density_config, grid2_config

from jelly_sim_node.simulation import Simulation

SIMULATED_S = 30.0
WINDOW_S = 10.0
STEP_WINDOW = 50  # steps per block of the start's profile
START_BLOCKS = 10


def sustained(cfg, threads: int) -> dict:
    """Step ``cfg`` from its random start for SIMULATED_S, timing every window."""
    numba.set_num_threads(threads)
    try:
        sim = Simulation(cfg).compile()  # both kernels, not inside a timed window
        sim.advance(1)  # one step; the start is otherwise untouched
        n = sim.n_agents
        per_window = round(WINDOW_S / sim.dt)
        start = []
        for _ in range(START_BLOCKS):
            t0 = time.perf_counter()
            sim.advance(STEP_WINDOW)
            start.append((time.perf_counter() - t0) / STEP_WINDOW / n * 1e9)
        windows, pairs, builds = [], [], []
        remaining = round(SIMULATED_S / sim.dt) - 1 - START_BLOCKS * STEP_WINDOW
        while remaining > 0:
            steps = min(per_window, remaining)
            built = sim.counters[2]
            t0 = time.perf_counter()
            sim.advance(steps)
            windows.append((time.perf_counter() - t0) / steps / n * 1e9)
            pairs.append(sim.neighbors.count[0] / n)
            builds.append((sim.counters[2] - built) / steps)
            remaining -= steps
    finally:
        numba.set_num_threads(1)
    return {"n": n, "threads": threads, "tank_m": cfg.tank.size,
            "median_ns_per_agent_step": round(float(np.median(windows)), 1),
            "worst_window_ns_per_agent_step": round(float(np.max(windows)), 1),
            "windows_ns_per_agent_step": [round(w, 1) for w in windows],
            "start_blocks_ns_per_agent_step": [round(w, 1) for w in start],
            "pairs_per_agent": [round(float(p), 3) for p in pairs],
            "builds_per_step": [round(float(b), 4) for b in builds]}


LOAD_STEPS = 300  # steps timed per kernel beside the busy process


def under_load(cfg) -> dict:
    """ns per agent-step of the serial, the threaded and the chosen kernel (`StepKernels`,
    "auto") while one busy process of the same priority holds a core, and of the threaded
    one without it: the cost of the threads' joins when the machine is shared."""
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    sim = Simulation(cfg).compile()
    sim.advance(1)
    n = sim.n_agents

    def cost(mode: str) -> float:
        sim.step_kernels.mode = mode
        t0 = time.perf_counter()
        sim.advance(LOAD_STEPS)
        return round((time.perf_counter() - t0) / LOAD_STEPS / n * 1e9, 1)

    out = {"n": n, "threads": numba.get_num_threads(), "steps": LOAD_STEPS,
           "threaded_alone_ns": cost("threaded")}
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        for mode in ("serial", "threaded", "auto"):
            out[f"{mode}_beside_a_busy_process_ns"] = cost(mode)
    finally:
        busy.kill()
        busy.wait()
        numba.set_num_threads(1)
    out["auto_ran"] = sim.step_kernels.in_use()
    return out


def run() -> dict:
    cores = numba.config.NUMBA_NUM_THREADS
    out = {"simulated_s": SIMULATED_S, "window_s": WINDOW_S, "step_window": STEP_WINDOW,
           "reference_1024_one_core": sustained(grid2_config(1024), 1)}
    for n in (16384, 131072):
        out[f"grid2_{n}"] = sustained(grid2_config(n), cores)
        out[f"fixed_density_{n}"] = sustained(fixed_density_config(n), cores)
    out["under_load_16384"] = under_load(fixed_density_config(16384))
    reference = out["reference_1024_one_core"]["median_ns_per_agent_step"]
    for key in ("grid2_131072", "fixed_density_131072"):
        out[f"{key}_over_reference"] = round(
            out[key]["median_ns_per_agent_step"] / reference, 2)
    return out


if __name__ == "__main__":
    figures = run()
    (HERE / "sustained.json").write_text(json.dumps(figures, indent=1) + "\n")
    print(json.dumps(figures, indent=1))
