"""Cost of the online fit (`twin.online_fit`, what jelly-fit-node runs in its worker per
window; section ``online_fit`` of results.json).

- ``trex_window``: the first 30 s of the whole-swarm TRex recording (~900 sunbleak per frame,
  1126 ids, 40 fps, calibrated to the 3 m tank), fed frame by frame into an `ObservedWindow`
  as the node receives them; the seconds per frame of that (``add``), of building the
  window's table, and of `fit_window` for a few (max_animals, n_bootstrap): the figure that
  says which settings keep a fit of the demo's window under ~20 s, with what each identifies.
- ``jelly_window``: a 15 s window of 40 simulated agents at 10 fps (the ROS test's).

One core (numba held to one thread), the machine's 2 cores shared: the load average before
and after is recorded; a figure taken at a load above 2 is slowed by the other jobs.

    .venv/bin/python benchmarks/bench_online_fit.py [--trex DIR]   # prints, merges into
    results.json (or run_benchmarks.py --only online_fit)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from jelly_analysis_node import load_tracks
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks
from jelly_sim_node.twin.online_fit import ObservedWindow, fit_window

HERE = Path(__file__).resolve().parent
TREX = (HERE.parent / ".." / "shared" / "data" / "tracking" / "trex_sunbleak1024"
        / "swarm_all_frames0-1999").resolve()
TREX_CALIBRATION = HERE.parent / "config" / "calibration_trex_demo.yaml"
WINDOW = 30.0  # [s]
SETTINGS = ((50, 2), (50, 4), (100, 2), (100, 4))  # (max_animals, n_bootstrap)


def _fit_figures(fit) -> dict:
    return {"seconds": round(fit.wall_time, 1), "identified": sorted(fit.estimates),
            "estimates": {k: [round(x, 4) if math.isfinite(x) else None for x in e]
                          for k, e in fit.estimates.items()},
            "animals": fit.animals, "fitted_animals": fit.fitted_animals}


def trex_window(path: Path = TREX) -> dict:
    if not path.is_dir():
        return {"skipped": f"no data at {path}"}
    tracks = load_tracks(path, calibration=TREX_CALIBRATION)
    window = ObservedWindow(WINDOW)
    frames = int(WINDOW * tracks.fps) + 1
    start = time.perf_counter()
    for k in range(frames):
        window.add(tracks.time[k], tracks.ids, tracks.positions[k])
    add = (time.perf_counter() - start) / frames
    start = time.perf_counter()
    table = window.tracks()
    build = time.perf_counter() - start
    out = {"frames": frames, "ids": table.n_ids, "fps": round(table.fps, 3),
           "add_ms_per_frame": round(1e3 * add, 3), "table_seconds": round(build, 3)}
    for animals, n_bootstrap in SETTINGS:
        fit = fit_window(table, 3.0, load_config(), n_bootstrap=n_bootstrap,
                         max_animals=animals)
        out[f"max_animals_{animals}_n_bootstrap_{n_bootstrap}"] = _fit_figures(fit)
        print(f"  TRex {animals} animals, n_bootstrap {n_bootstrap}: {fit.wall_time:.1f} s",
              flush=True)
    return out


def jelly_window() -> dict:
    fps = 10.0
    cfg = load_config(overrides={"agents.n": 40, "swimming.v0": 0.25, "noise.d_theta": 1.0,
                                 "signaling.eps_phi0": 0.0, "run.dt": frame_step(fps)})
    tracks = tracked(simulate_tracks(cfg, fps, 15.0, seed=1), noise=0.01, missing=0.02,
                     swaps=0, seed=2)
    dx = cfg.tank.size / cfg.tank.cells
    window = ObservedWindow(15.0)
    for k in range(tracks.n_frames):
        window.add(tracks.time[k], tracks.ids, tracks.positions[k])
    fit = fit_window(window.tracks((dx, dx)), cfg.tank.size - 2 * dx, load_config())
    return {"frames": tracks.n_frames, "n_bootstrap": 4, **_fit_figures(fit)}


def run(trex: Path = TREX) -> dict:
    load = os.getloadavg()[0]
    out = {"jelly_window": jelly_window(), "trex_window": trex_window(trex)}
    out["load_average"] = [round(load, 2), round(os.getloadavg()[0], 2)]
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trex", type=Path, default=TREX, help="the whole-swarm recording")
    figures = run(parser.parse_args().trex)
    print(json.dumps(figures, indent=2))
    results = HERE / "results.json"
    merged = json.loads(results.read_text()) if results.exists() else {}
    merged["online_fit"] = figures
    results.write_text(json.dumps(merged, indent=2) + "\n")
