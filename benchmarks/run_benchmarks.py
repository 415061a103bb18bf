"""Cost figures of the twin: prints them and writes them to a JSON file.

    .venv/bin/python benchmarks/run_benchmarks.py --out benchmarks/results.json [--quick]
    (or `make bench`)

Simulation core (issue 2): cost per agent-step of the full Heun step (all terms, tracer
included) on grid 2 at N = 256 ... 131072, the same step in plain NumPy side by side, the wall
time of the paper's grid-2 sink run (N = 1024, 7200 s), and the warm start of `jelly-sim run`.
Other areas add their figures through their own modules (bench_*.py with ``run() -> dict``).
Times are wall-clock on one core (numba held to one thread), best of a few repeats, after
WARMUP_STEPS steps (1 s simulated) that leave the transient of the random start; the core's
step costs are measured again on every core of the machine (or NUMBA_NUM_THREADS of them),
where runs of stepper.THREADED_FROM agents or more share each step out to threads.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", str(os.cpu_count() or 1))

import numba
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests" / "reference"))  # the NumPy reference step

from jelly_sim_node import params
from jelly_sim_node.physics import stepper
from jelly_sim_node.simulation import Simulation

GRID2 = ROOT / "config" / "grid2_sink.yaml"


def grid2_config(n: int) -> params.Config:
    """Grid 2 with every agent term on: tracer response active from the start (phi inside the
    window), counter-current and turbulence coefficients at their defaults."""
    box = 72.0 if n <= 4096 else 80.0
    return params.load_config(GRID2, {"agents.n": n, "agents.init_box": box})


def prime_tracer(sim: Simulation) -> None:
    # phi = 0.1 +- 0.05: inside the S_phi2 = 0.03 window everywhere, so eps_phi is evaluated
    # with its gradient for every agent (the expensive branch), as in a clustering run.
    xx, yy = np.meshgrid(sim.grid.x_centres, sim.grid.y_centres)
    sim.set_tracer(0.1 + 0.05 * np.sin(xx / 7.0) * np.cos(yy / 5.0))


# Steps run before timing: the uniform random start overlaps agents, and at N = 131072 the
# first steps' repulsion kicks rebuild the Verlet list three times as often as later on.
WARMUP_STEPS = 100


def ns_per_agent_step(sim: Simulation, steps: int, repeats: int = 3) -> float:
    sim.advance(WARMUP_STEPS)  # compiles, warms caches, leaves the start's transient
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.advance(steps)
        best = min(best, time.perf_counter() - t0)
    return best / steps / sim.n_agents * 1e9


def numpy_ns_per_agent_step(n: int, steps: int) -> float:
    import numpy_step

    sim = Simulation(grid2_config(n))
    prime_tracer(sim)
    ref = numpy_step.NumpyStepper(sim)
    ref.step()
    t0 = time.perf_counter()
    for _ in range(steps):
        ref.step()
    return (time.perf_counter() - t0) / steps / n * 1e9


def step_costs(quick: bool, configs) -> tuple[dict, dict]:
    """ns per agent-step of each (N, config), and what the neighbour search sees there:
    listed pairs per agent and list builds per step."""
    out, search = {}, {}
    for n, cfg in configs:
        sim = Simulation(cfg)
        prime_tracer(sim)
        # Fewer steps as N grows, but no more than N = 1024's below it: the primed tracer
        # gathers agents within a couple of minutes, and a longer run of N = 256 timed a
        # clustered swarm (1.1 listed pairs per agent against 0.06).
        steps = max(10 if quick else 20, int((200 if quick else 1000) * 1024 / max(n, 1024)))
        out[str(n)] = round(ns_per_agent_step(sim, steps), 1)
        builds = sim.counters[2]
        sim.advance(steps)
        search[str(n)] = {"pairs_per_agent": round(sim.neighbors.count[0] / n, 3),
                          "builds_per_step": round((sim.counters[2] - builds) / steps, 3)}
        print(f"  N = {n:6d}: {out[str(n)]:7.1f} ns per agent-step "
              f"({search[str(n)]['pairs_per_agent']:.3f} listed pairs per agent)")
    return out, search


def cost_exponent(costs: dict) -> float:
    """alpha of a step's cost ~ N^alpha between N = 1024 and 131072 (1: linear, 2: all pairs)."""
    return round(1.0 + math.log(costs["131072"] / costs["1024"]) / math.log(128.0), 3)


def fixed_density_overrides(n: int) -> dict:
    """The keys over grid 2 that keep its N = 1024 swarm density and cells per agent at N, the
    tank and its grid scaled with sqrt(N)."""
    cells = round(41 * math.sqrt(n / 1024)) | 1
    return {"agents.n": n, "agents.init_box": 72.0 * cells / 41,
            "tank.size": 90.0 * cells / 41, "tank.cells": cells}


def fixed_density_config(n: int) -> params.Config:
    """Grid 2's density at N (`fixed_density_overrides`): what N alone costs, without the
    neighbours that crowding one tank adds."""
    return params.load_config(GRID2, fixed_density_overrides(n))


def sink_run_wall_time(quick: bool) -> dict:
    duration = 600.0 if quick else 7200.0
    cfg = params.load_config(GRID2, {"run.duration": duration})
    sim = Simulation(cfg)
    sim.advance(1)
    t0 = time.perf_counter()
    sim.run(duration=duration)  # includes the per-frame Python work of the output schedule
    wall = time.perf_counter() - t0
    return {"simulated_s": duration, "wall_s": round(wall, 1),
            "wall_s_for_7200s": round(wall * 7200.0 / duration, 1)}


def flow_overhead(quick: bool) -> dict:
    """Wall time per simulated second of the inflow tank (solver, agent coupling, advected
    tracer) against the same swarm in still water, N = 1024 on grid 2."""
    duration = 50.0 if quick else 200.0
    out = {}
    for name, path in (("quiescent", GRID2), ("inflow", ROOT / "config" / "grid2_flow.yaml")):
        sim = Simulation(params.load_config(path, {"run.duration": duration}))
        sim.advance(1)
        t0 = time.perf_counter()
        sim.advance(round(duration / sim.dt))
        out[name] = (time.perf_counter() - t0) / duration
    return {"quiescent_wall_s_per_sim_s": round(out["quiescent"], 4),
            "inflow_wall_s_per_sim_s": round(out["inflow"], 4),
            "overhead_wall_s_per_sim_s": round(out["inflow"] - out["quiescent"], 4)}


def warm_start() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(Path(sys.executable).with_name("jelly-sim")), "run", "--quiet",
               "--duration", "1", "--out", str(Path(tmp) / "w.nc")]
        subprocess.run(cmd, check=True)  # fills the numba cache if needed
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        return {"jelly_sim_run_1s_wall_s": round(time.perf_counter() - t0, 2)}


def both_series(quick: bool, sizes) -> tuple[dict, dict, dict]:
    """Grid 2 at ``sizes`` and grid 2's density in scaled tanks at those from 1024 on:
    (grid-2 costs, its neighbour search, fixed-density costs), each series' exponent printed."""
    costs, search = step_costs(quick, [(n, grid2_config(n)) for n in sizes])
    print(f"  cost of a step ~ N^{cost_exponent(costs)} from N = 1024 to 131072")
    print("  the same density as N = 1024 (tank and grid scaled with sqrt(N)):")
    fixed, _ = step_costs(quick, [(n, fixed_density_config(n)) for n in sizes if n >= 1024])
    print(f"  cost of a step ~ N^{cost_exponent(fixed)} from N = 1024 to 131072")
    return costs, search, fixed


def all_cores(quick: bool, sizes) -> dict:
    """`both_series` with numba's every thread: what a run on this machine costs (one core
    below stepper.THREADED_FROM agents)."""
    threads = numba.config.NUMBA_NUM_THREADS
    print(f"  on {threads} cores (threaded from N = {stepper.THREADED_FROM}):")
    numba.set_num_threads(threads)
    try:
        costs, _, fixed = both_series(quick, sizes)
    finally:
        numba.set_num_threads(1)
    return {"threads": threads, "ns_per_agent_step": costs,
            "linearity_131072_over_1024": round(costs["131072"] / costs["1024"], 2),
            "cost_exponent_1024_to_131072": cost_exponent(costs),
            "fixed_density_ns_per_agent_step": fixed,
            "fixed_density_131072_over_1024": round(fixed["131072"] / fixed["1024"], 2),
            "fixed_density_cost_exponent_1024_to_131072": cost_exponent(fixed)}


def core(quick: bool) -> dict:
    print("simulation core (grid 2, all terms, tracer included, one core):")
    sizes = (256, 1024, 16384, 131072)
    costs, search, fixed = both_series(quick, sizes)
    machine = all_cores(quick, sizes[1:])
    base = {}
    for n in (1024, 16384):
        base[str(n)] = round(numpy_ns_per_agent_step(n, 20 if n == 1024 else 5), 1)
        print(f"  NumPy baseline N = {n}: {base[str(n)]:.1f} ns per agent-step "
              f"({base[str(n)] / costs[str(n)]:.1f}x slower than compiled)")
    sink = sink_run_wall_time(quick)
    print(f"  grid-2 sink run: {sink['wall_s']} s for {sink['simulated_s']:g} s simulated "
          f"(-> {sink['wall_s_for_7200s']} s for 7200 s)")
    flow = flow_overhead(quick)
    print(f"  inflow tank over still water: +{flow['overhead_wall_s_per_sim_s'] * 1e3:.1f} ms "
          f"wall per simulated second ({flow['inflow_wall_s_per_sim_s'] * 1e3:.1f} vs "
          f"{flow['quiescent_wall_s_per_sim_s'] * 1e3:.1f})")
    warm = warm_start()
    print(f"  warm start of `jelly-sim run --duration 1`: {warm['jelly_sim_run_1s_wall_s']} s")
    return {
        "ns_per_agent_step": costs,
        "numpy_ns_per_agent_step": base,
        "speedup_vs_numpy": {k: round(base[k] / costs[k], 1) for k in base},
        "linearity_131072_over_1024": round(costs["131072"] / costs["1024"], 2),
        "cost_exponent_1024_to_131072": cost_exponent(costs),
        "neighbour_search": search,
        "fixed_density_ns_per_agent_step": fixed,
        "fixed_density_131072_over_1024": round(fixed["131072"] / fixed["1024"], 2),
        "fixed_density_cost_exponent_1024_to_131072": cost_exponent(fixed),
        "all_cores": machine,
        "grid2_sink_run": sink,
        "flow_scenario": flow,
        "warm_start": warm,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(HERE / "results.json"))
    parser.add_argument("--quick", action="store_true", help="shorter runs, extrapolated")
    parser.add_argument("--only", nargs="*", help="sections to run (core, statistics, ...)")
    args = parser.parse_args(argv)
    numba.set_num_threads(1)  # one core, but where a section says otherwise
    results = {"machine": {"python": platform.python_version(), "cpu": platform.processor(),
                           "cores": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M")}}
    sections = {"core": lambda: core(args.quick)}
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        sections[name] = importlib.import_module(path.stem).run
    for name, fn in sections.items():
        if args.only and name not in args.only:
            continue
        print(f"[{name}]")
        results[name] = fn()
        if name != "core":
            print(json.dumps(results[name], indent=1)[:4000])
    out = Path(args.out)
    if args.only and out.exists():  # the other sections keep their last figures
        results = {**json.loads(out.read_text()), **results}
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
