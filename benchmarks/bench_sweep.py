"""Cost of reproducing the paper: wall time of each experiment's sweep at the paper's settings
on this machine, of all of them together, and the speed-up from 1 to 2 dask workers.

    python benchmarks/bench_sweep.py            # prints and writes benchmarks/sweep.json
    python benchmarks/bench_sweep.py --quick    # shorter measurements, more extrapolation

What is measured and what is extrapolated (every figure in the JSON says which):

- per experiment, one task (simulate + analyse + write, exactly what a sweep worker does) of
  the sweep's most clustered point, run in this process at the paper's N and settings for
  ``measured_s`` simulated seconds: the full 900 s on grid 1; 600 s on grid 2 (300 s with
  --quick), extrapolated linearly to 7200 s (simulation and analysis both scale with the
  number of steps and frames; later, more clustered states may cost more or less);
- the speed-up from 1 to 2 workers: the same small sweep (8 tasks) on a loopback LocalCluster
  with 1 and then 2 workers, workers warmed up first, cluster start-up excluded;
- the estimate of a whole experiment: tasks x task cost / (workers x measured parallel
  efficiency), plus the measured cluster start-up. The machine's load average is recorded:
  other jobs on these 2 cores slow everything down.

`run() -> dict` returns the figures (seconds of wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numba

from jelly_sim_node.apps import sweep as sw

HERE = Path(__file__).resolve().parent
SWEEPS = HERE.parent / "sweeps"
TARGET_S = 3600.0
#: per sweep file: the point measured (its most clustered / most expensive one)
MEASURED_POINT = {
    "exp1_eps_phi0": {"eps_phi0": 0.64},
    "exp1_sphi2_dphi": {"s_phi2": 0.01, "d_phi": 0.1},
    "exp2_gamma": {"gamma": 0.0016},
    "exp3_behaviours": {"behaviour": "all"},
    "exp3_eps_phi0": {"eps_phi0": 0.16},
}


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def task_cost(path: Path, measured: float, workdir: Path) -> dict:
    """One task of the sweep at ``path`` for ``measured`` s, in this process."""
    full = sw.load_sweep(path)
    short = sw.load_sweep(path, duration=min(measured, full.duration))
    want = MEASURED_POINT[full.name]
    task = next(t for t in short.tasks(workdir / full.name) if t.run == 0 and all(
        t.params[k] == v for k, v in want.items()))
    result = sw.run_task(task)
    scale = full.duration / short.duration
    sim, ana = result["wall_sim_s"], result["wall_analysis_s"]
    per_task = result["wall_s"] * scale
    tasks = len(full.tasks(workdir))
    return {
        "point": want, "measured_simulated_s": short.duration,
        "paper_simulated_s": full.duration, "extrapolated": scale > 1,
        "measured_wall_s": {"simulate_and_write": round(sim, 2), "analyse": round(ana, 2),
                            "task": round(result["wall_s"], 2)},
        "task_wall_s_at_paper_duration": round(per_task, 1),
        "tasks": tasks, "runs_per_point": full.runs, "points": tasks // full.runs,
        "serial_wall_s": round(per_task * tasks, 1),
    }


def _sweep_wall(client, sweep: sw.Sweep, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    started = time.perf_counter()
    report = sw.run_sweep(sweep, out, client=client, progress=False, log=lambda _: None)
    if not report.ok:
        raise RuntimeError(f"benchmark sweep failed: {report.failed[0]['error']}")
    return time.perf_counter() - started


def speedup(workdir: Path, duration: float) -> dict:
    """The same 8-task sweep on 1 and on 2 workers (warmed up, start-up excluded)."""
    from distributed import Client

    path = SWEEPS / "exp1_eps_phi0.yaml"
    sweep = sw.load_sweep(path, quick=True, runs=4, duration=duration)
    warm = sw.load_sweep(path, quick=True, runs=1, duration=5.0)
    out = {}
    for n in (1, 2):
        started = time.perf_counter()
        with sw.local_cluster(n) as cluster, Client(cluster) as client:
            startup = time.perf_counter() - started
            _sweep_wall(client, warm, workdir / f"warm{n}")  # workers load the kernels
            wall = _sweep_wall(client, sweep, workdir / f"speedup{n}")
        out[n] = {"cluster_start_s": round(startup, 2), "sweep_wall_s": round(wall, 2)}
        print(f"  {len(sweep.tasks(workdir))} tasks of {duration:g} s on {n} worker(s): "
              f"{wall:.1f} s (cluster start {startup:.1f} s)")
    s = out[1]["sweep_wall_s"] / out[2]["sweep_wall_s"]
    return {"tasks": len(sweep.tasks(workdir)), "simulated_s_per_task": duration,
            "workers_1": out[1], "workers_2": out[2], "speedup_1_to_2": round(s, 2),
            "parallel_efficiency_2": round(s / 2, 2)}


def run(quick: bool = False) -> dict:
    workdir = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    load_before = _load()
    try:
        print("sweep cost (tasks measured in this process, one core):")
        warm = sw.load_sweep(SWEEPS / "exp1_eps_phi0.yaml", quick=True, runs=1, duration=5.0)
        sw.run_task(warm.tasks(workdir / "warm")[0])  # load the compiled kernels
        sw.run_task(sw.load_sweep(SWEEPS / "exp3_behaviours.yaml", quick=True, duration=5.0)
                    .tasks(workdir / "warm3")[0])
        experiments = {}
        for path in sorted(SWEEPS.glob("*.yaml")):
            grid2 = sw.load_sweep(path).duration > 900
            measured = (300.0 if quick else 600.0) if grid2 else (300.0 if quick else 900.0)
            cost = task_cost(path, measured, workdir)
            experiments[path.stem] = cost
            print(f"  {path.stem}: one task {cost['measured_wall_s']['task']:.1f} s for "
                  f"{cost['measured_simulated_s']:g} s simulated -> "
                  f"{cost['task_wall_s_at_paper_duration']:.0f} s at "
                  f"{cost['paper_simulated_s']:g} s{' (extrapolated)' if cost['extrapolated'] else ''}"
                  f"; {cost['tasks']} tasks -> {cost['serial_wall_s'] / 3600:.2f} h on 1 core")
        print("speed-up from 1 to 2 workers:")
        speed = speedup(workdir, 60.0 if quick else 120.0)
        efficiency = speed["parallel_efficiency_2"]
        start = speed["workers_2"]["cluster_start_s"]
        for name, cost in experiments.items():
            for n in (1, 2):
                eff = 1.0 if n == 1 else efficiency
                cost[f"estimated_wall_s_{n}_workers"] = round(
                    cost["serial_wall_s"] / (n * eff) + start, 1)
        total = {n: round(sum(c[f"estimated_wall_s_{n}_workers"] for c in experiments.values()),
                          1) for n in (1, 2)}
        print(f"all experiments at the paper's settings: {total[2] / 3600:.2f} h on 2 workers "
              f"({total[1] / 3600:.2f} h on 1); target {TARGET_S / 3600:g} h: "
              f"{'met' if total[2] <= TARGET_S else 'NOT met'}")
        for name, cost in experiments.items():
            print(f"  {name}: {cost['estimated_wall_s_2_workers'] / 60:.1f} min on 2 workers")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return {
        "benchmark": "paper_sweeps", "quick": quick,
        "machine": {"python": platform.python_version(), "processor": platform.machine(),
                    "cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                    "load_average_before": load_before, "load_average_after": _load(),
                    "date": time.strftime("%Y-%m-%d %H:%M")},
        "method": ("task cost measured in-process at the paper's N and settings (grid 1: the "
                   "full 900 s; grid 2: a shorter run extrapolated linearly to 7200 s); "
                   "experiment wall = tasks x task cost / (workers x measured parallel "
                   "efficiency) + cluster start-up"),
        "experiments": experiments, "speedup": speed,
        "total_estimated_wall_s": {"1_worker": total[1], "2_workers": total[2]},
        "target_wall_s": TARGET_S, "target_met_2_workers": total[2] <= TARGET_S,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter measured runs")
    parser.add_argument("--out", default=str(HERE / "sweep.json"))
    args = parser.parse_args(argv)
    results = run(args.quick)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
