"""Cost of the fit-quality observables (`jelly_analysis_node.observables`).

Cases: a 64-agent, 60 s grid-1 twin run at 10 fps (the collective inference's simulation:
its collective summaries, every statistic, and the run itself, so the simulations per second
with their summaries on one core), the whole-swarm TRex window (~900 fish visible per frame,
2000 frames at 40 fps: every statistic, when the shared data are present), and `fit_quality`
of the 64-agent case (one run of each config). Best (min) and median of a few repeats,
one core.

    .venv/bin/python benchmarks/bench_observables.py   # prints, merges into results.json
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from timing import sample_seconds

from jelly_analysis_node.observables import COLLECTIVE, Observables
from jelly_analysis_node.statistics import TankGeometry
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.quality import fit_quality
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
from paths import SHARED_TRACKING

TREX_SWARM = SHARED_TRACKING / "trex_sunbleak1024" / "swarm_all_frames0-1999"
TREX_CALIBRATION = (ROOT / "src" / "jelly_analysis_node" / "jelly_analysis_node" / "data"
                    / "calibration_trex_demo.yaml")
FPS = 10.0


def _time_s(fn, repeats: int) -> dict[str, float]:
    samples = sample_seconds(fn, repeats)
    return {"median_s": round(float(np.median(samples)), 5),
            "min_s": round(float(np.min(samples)), 5)}


def run(repeats: int = 10) -> dict:
    cfg = load_config(ROOT / "config" / "grid1_quiescent.yaml",
                      {"agents.n": 64, "run.dt": frame_step(FPS)})
    tank = TankGeometry.walled(cfg.tank.size, cfg.tank.cells)
    tracks = simulate_tracks(cfg, FPS, 60.0, seed=1)
    collective = Observables(tank, names=COLLECTIVE)
    every = Observables(tank)
    run_s = _time_s(lambda: simulate_tracks(cfg, FPS, 60.0, seed=2), repeats)
    summaries_s = _time_s(lambda: collective.compute(tracks).result.summaries(), repeats)
    out = {
        "grid1 N=64, 60 s at 10 fps": {
            "collective summaries": summaries_s,
            "every statistic": _time_s(lambda: every.compute(tracks).result.summaries(),
                                       repeats),
            "the twin run (simulate_tracks)": run_s,
            "runs per second with collective summaries, one core": round(
                1.0 / (run_s["min_s"] + summaries_s["min_s"]), 2),
            "frames sampled": collective.result.n_frames_sampled,
        },
        "fit_quality, N=64, 60 s, one run per config": _time_s(
            lambda: fit_quality(tracks, tank, cfg, cfg.updated({"swimming.v0": 0.3})),
            max(1, repeats // 5)),
    }
    if TREX_SWARM.is_dir():
        from jelly_analysis_node import load_tracks

        trex = load_tracks(TREX_SWARM, calibration=TREX_CALIBRATION)
        trex_tank = TankGeometry.walled(3.0, 41)
        observables = Observables(trex_tank, cluster_radius=0.05)
        visible = np.isfinite(trex.positions[..., 0]).sum(axis=1)
        out["TRex whole swarm, every statistic"] = {
            **_time_s(lambda: observables.compute(trex), 2),
            "frames": trex.n_frames, "ids": trex.n_ids,
            "median visible per frame": int(np.median(visible))}
    out["load_average"] = os.getloadavg()[0]
    return out


if __name__ == "__main__":
    figures = run()
    print(json.dumps(figures, indent=1))
    results_path = HERE / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    results["observables"] = figures
    results_path.write_text(json.dumps(results, indent=2) + "\n")
    print(f"merged into {results_path}")
