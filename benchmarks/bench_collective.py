"""Throughput of the collective fit (`twin.fit.collective`) and the wall time of its ABC
recovery (section ``collective`` of results.json).

- ``one_call``: one forward simulation in this process, one core: building the
  `Simulation`, running 60 s of 64 agents on grid 1 (recorded at 2 fps), the summaries;
  median of a few repeats, for the paper's grid-1 start (28 m square) and the bloom (3 m).
- ``dask``: forward simulations per second on a warm loopback LocalCluster of two workers
  (the model pickled to the workers, each call in the worker's process), eps_phi0 spread
  over its prior; the figure the issue asks for (>= 10 per second).
- ``recovery``: the ABC recovery of tests/unit/test_collective_fit.py (64 agents from a 3 m
  square, 60 s, eps_phi0 = 0.1, prior 0 to 0.64, 50 particles, 4 generations, seed 1) on
  the same cluster: its wall time, simulations, their rate through pyabc and the seeded
  sampler, and the estimate.

The machine's 2 cores are shared: the load average before and after is recorded, and a
figure taken at a load above 2 is slowed by the other jobs.

    .venv/bin/python benchmarks/bench_collective.py   # prints, merges into results.json
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import cloudpickle
import numpy as np

from jelly_sim_node import load_config
from jelly_sim_node.dask_cluster import local_cluster
from jelly_sim_node.simulation import Simulation
from jelly_sim_node.twin.fit import collective as co
from jelly_sim_node.twin.fit.collective_model import CollectiveModel, tank_of
from jelly_sim_node.twin.fit.twin_runs import simulate_tracks

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers need not import this file
HERE = Path(__file__).resolve().parent
GRID1 = HERE.parent / "config" / "grid1_quiescent.yaml"
FPS, DURATION, N = 2.0, 60.0, 64
TRUE_EPS_PHI0, PRIOR = 0.1, (0.0, 0.64)


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def one_call(init_box: float, repeats: int = 5) -> dict:
    cfg = load_config(GRID1, {"agents.n": N, "agents.init_box": init_box,
                              "signaling.eps_phi0": TRUE_EPS_PHI0})
    model = CollectiveModel(cfg.to_json(), FPS, DURATION)
    tank = tank_of(cfg)
    model({})  # loads the kernels
    build, total, summaries = [], [], []
    for seed in range(repeats):
        start = time.perf_counter()
        Simulation(cfg, seed=seed)
        build.append(time.perf_counter() - start)
        start = time.perf_counter()
        tracks = simulate_tracks(cfg, FPS, DURATION, seed=seed)
        total.append(time.perf_counter() - start)
        start = time.perf_counter()
        model.summaries(tracks, tank)
        summaries.append(time.perf_counter() - start)
    return {"init_box_m": init_box, "construction_s": round(float(np.median(build)), 5),
            "simulation_s": round(float(np.median(total)), 5),
            "summaries_s": round(float(np.median(summaries)), 5),
            "per_call_s": round(float(np.median(total) + np.median(summaries)), 5)}


def timed_call(model: CollectiveModel, parameters: dict) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one call on the worker."""
    cpu, wall = time.process_time(), time.perf_counter()
    model(parameters)
    return time.process_time() - cpu, time.perf_counter() - wall


def dask_rate(client, init_box: float, calls: int) -> dict:
    """Calls per second on the cluster; and the rate the workers' CPU time alone would
    allow (workers / CPU seconds per call), which other jobs on the cores do not lower."""
    cfg = load_config(GRID1, {"agents.n": N, "agents.init_box": init_box})
    model = CollectiveModel(cfg.to_json(), FPS, DURATION)
    client.gather([client.submit(model, {}, workers=[a], pure=False) for a in client.nthreads()])
    grid = np.linspace(*PRIOR, calls)
    start = time.perf_counter()
    times = np.array(client.gather(client.map(
        timed_call, [model] * calls, [{"signaling.eps_phi0": float(e)} for e in grid],
        pure=False)))
    wall = time.perf_counter() - start
    workers = len(client.nthreads())
    return {"init_box_m": init_box, "calls": calls, "workers": workers,
            "wall_s": round(wall, 3), "simulations_per_s": round(calls / wall, 2),
            "cpu_s_per_call": round(float(times[:, 0].mean()), 5),
            "wall_s_per_call_on_worker": round(float(times[:, 1].mean()), 5),
            "simulations_per_s_cpu_bound": round(workers / float(times[:, 0].mean()), 2)}


def recovery(scheduler: str) -> dict:
    base = load_config(GRID1, {"agents.n": N, "agents.init_box": 3.0})
    truth = base.updated({"signaling.eps_phi0": TRUE_EPS_PHI0})
    observed = co.summaries_of(simulate_tracks(truth, FPS, DURATION, seed=2**40 + 7), base)
    generations = []
    start = time.perf_counter()
    fit = co.infer_collective(observed, base, {"eps_phi0": PRIOR}, fps=FPS, duration=DURATION,
                              population_size=50, generations=4, seed=1, scheduler=scheduler,
                              log=generations.append)
    wall = time.perf_counter() - start
    est = fit.estimates["signaling.eps_phi0"]
    run = fit.total_simulations + fit.discarded_simulations
    return {"wall_s": round(wall, 2), "simulations": fit.total_simulations,
            "discarded": fit.discarded_simulations,
            "simulations_per_s": round(run / wall, 2),
            "eps_phi0_true": TRUE_EPS_PHI0, "median": round(est.median, 4),
            "interval_90": [round(est.low, 4), round(est.high, 4)],
            "narrowing": round((PRIOR[1] - PRIOR[0]) / (est.high - est.low), 2),
            "epsilons": [round(float(e), 4) for e in fit.epsilons],
            "acceptance_rates": [round(float(a), 3) for a in fit.acceptance_rates]}


def run(quick: bool = False) -> dict:
    out = {"benchmark": "collective_fit", "load_before": _load(),
           "one_call": [one_call(28.0), one_call(3.0)]}
    with local_cluster(2) as cluster:
        from distributed import Client

        with Client(cluster) as client:
            out["dask"] = [dask_rate(client, box, 40 if quick else 200) for box in (28.0, 3.0)]
        out["recovery"] = recovery(cluster.scheduler_address)
    out["load_after"] = _load()
    return out


def main() -> int:
    results = run("--quick" in sys.argv)
    print(json.dumps(results, indent=1))
    path = HERE / "results.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data["collective"] = results
    path.write_text(json.dumps(data, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
