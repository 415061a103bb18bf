"""Cost of the Navier-Stokes flow: one solver step on the paper's tank at 41 x 41 and 161 x 161
cells, the snapshot the agents read, and the solver's wall time per simulated second.

    python benchmarks/bench_flow.py            # prints and writes benchmarks/flow.json

`run()` returns the figures as a dict (milliseconds and seconds of wall time).
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numba
import numpy as np

from jelly_sim_node import params
from jelly_sim_node.flow.navier_stokes import NavierStokes
from jelly_sim_node.flow.providers import snapshot_steps
from jelly_sim_node.physics.grid import Grid

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / "config" / "grid2_flow.yaml"


def _best_ms(fn, repeats: int, rounds: int = 5) -> float:
    best = np.inf
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        best = min(best, (time.perf_counter() - start) / repeats)
    return best * 1e3


def bench_grid(cells: int, spinup: float = 600.0) -> dict:
    cfg = params.load_config(CONFIG, {"tank.cells": cells})
    grid = Grid.from_config(cfg)
    start = time.perf_counter()
    solver = NavierStokes(grid, cfg.flow)
    setup_s = time.perf_counter() - start  # includes the LU factorisation of the Laplacian
    solver.advance(spinup)  # a developed jet, and the numba kernels compiled
    repeats = max(5, int(2000 / cells**2 * 40))
    step_ms = _best_ms(solver.step, repeats)
    snapshot_ms = _best_ms(solver.snapshot, repeats)
    every = snapshot_steps(solver.dt)
    per_flow_second = (step_ms + snapshot_ms / every) / 1e3 / solver.dt
    return {
        "cells": cells,
        "fluid_cells": int(grid.fluid.sum()),
        "dt_s": solver.dt,
        "setup_s": setup_s,
        "step_ms": step_ms,
        "snapshot_ms": snapshot_ms,
        "wall_s_per_simulated_s": per_flow_second,
        "wall_s_for_7200_s": per_flow_second * 7200.0,
    }


def run() -> dict:
    """Flow step cost on 41 x 41 and 161 x 161 (the paper's grid 2 tank, inflow config)."""
    return {
        "benchmark": "navier_stokes_flow",
        "config": str(CONFIG.relative_to(HERE.parent)),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "numba_threads": numba.get_num_threads(),
        "grids": {str(c): bench_grid(c) for c in (41, 161)},
    }


if __name__ == "__main__":
    results = run()
    for cells, r in results["grids"].items():
        print(f"{cells:>4} x {cells:<4}: step {r['step_ms']:.3f} ms (dt {r['dt_s']:.3g} s), "
              f"snapshot {r['snapshot_ms']:.3f} ms, setup {r['setup_s'] * 1e3:.1f} ms, "
              f"{r['wall_s_per_simulated_s'] * 1e3:.3f} ms wall per simulated s "
              f"({r['wall_s_for_7200_s']:.2f} s for 7200 s)")
    out = HERE / "flow.json"
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")
