"""Coverage and cost of the heading-dynamics fit (issue 18: "over at least 20 replicate
synthetic data sets, the 95 % intervals of V0 and tau_p contain the truth in at least 85 % of
them; recorded in benchmarks/results.json with the cost of a fit").

Replicates: the simulator with different seeds (100, 101, ...: not those the method was
developed on), a grid-1-like 30 m tank, 24 agents far apart
(no tracer coupling, still water), V0 = 0.15 m/s, lambda_theta = 2 1/s, D_theta = 0.05
rad^2/s^3 (tau_p = 80 s), 300 s at 10 fps and 200 s at 40 fps; the frames near walls and
other agents cut out (the heading model has neither), then 1 cm position noise, 5 % of the
frames missing and two id swaps. Each is fitted by `HeadingDynamics` with its defaults. Per
frame rate: the fraction of the 95 % intervals that hold the truth (V0, tau_p, lambda_theta,
D_theta), the median relative error of the estimates (signed: the bias, and absolute) and of
the filter's uncorrected ones, the intervals' median relative half width, the log-likelihood
excess (the model's goodness of fit) and the seconds per fit (one core).

Then the cost of a real fit: the whole-swarm TRex recording (~900 fish per frame, 2000
frames at 40 fps), a random subset of animals (``HeadingDynamics.max_animals``), if the
shared data are there.

    .venv/bin/python benchmarks/bench_fit.py [--replicates 20] [--fps 10 40] [--trex DIR]
    (prints, writes benchmarks/fit.json and the "fit" entry of benchmarks/results.json)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from scipy import special

from jelly_analysis_node import load_tracks
from jelly_analysis_node.kinematics.heading import HeadingDynamics
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.kinematics_fit import free_swimming
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

HERE = Path(__file__).resolve().parent
TREX = (HERE.parent / ".." / "shared" / "data" / "tracking" / "trex_sunbleak1024"
        / "swarm_all_frames0-1999").resolve()
TREX_CALIBRATION = HERE.parent / "config" / "calibration_trex_demo.yaml"

V0, LAMBDA_THETA, D_THETA = 0.15, 2.0, 0.05
TANK = 30.0
DURATION = {10.0: 300.0, 40.0: 200.0}  # s
FIRST_SEED = 100


def recording(fps: float, seed: int):
    cfg = load_config(overrides={
        "agents.n": 24, "agents.init_box": 20.0, "tank.size": TANK, "tank.cells": 41,
        "run.dt": frame_step(fps), "swimming.v0": V0, "noise.lambda_theta": LAMBDA_THETA,
        "noise.d_theta": D_THETA, "signaling.eps_phi0": 0.0, "flow.kind": "none"})
    true = simulate_tracks(cfg, fps, DURATION[fps], seed=seed, source=f"seed {seed}")
    return tracked(free_swimming(true, wall_margin=2.0, contact_margin=0.5, inner_size=TANK),
                   noise=0.01, missing=0.05, swaps=2, seed=seed)


def coverage(fps: float, replicates: int) -> dict:
    truth = {"swimming_speed": V0, "persistence_time": LAMBDA_THETA ** 2 / D_THETA,
             "lambda_theta": LAMBDA_THETA, "d_theta": D_THETA}
    raw_names = {"swimming_speed": "mean_speed"}
    held = {k: [] for k in truth}
    error = {k: [] for k in truth}
    raw_error = {k: [] for k in truth}
    width = {k: [] for k in truth}
    seconds, frames, excess = [], [], []
    for seed in range(FIRST_SEED, FIRST_SEED + replicates):
        tracks = recording(fps, seed)
        start = time.perf_counter()
        fit = HeadingDynamics(per_animal=False, seed=seed).compute(tracks).result
        seconds.append(time.perf_counter() - start)
        frames.append(fit.data.observed_frames)
        excess.append(fit.log_likelihood_excess)
        for k, x in truth.items():
            e = getattr(fit, k)
            held[k].append(e.contains(x))
            error[k].append(e.value / x - 1.0)  # NaN where not identified
            width[k].append(math.sqrt(e.high / e.low) - 1.0)  # relative half width
            raw = fit.uncorrected[raw_names.get(k, k)]
            if k == "swimming_speed":
                raw /= float(special.i0e(fit.jv))
            raw_error[k].append(raw / x - 1.0)
        print(f"  {fps:g} fps seed {seed}: {seconds[-1]:.1f} s, "
              + ", ".join(f"{k} {error[k][-1]:+.3f}{'' if held[k][-1] else ' (out)'}"
                          for k in truth), flush=True)
    return {
        "replicates": replicates, "duration_s": DURATION[fps], "animals": 24,
        "observed_frames_per_fit": int(np.median(frames)),
        "coverage_95": {k: round(float(np.mean(v)), 3) for k, v in held.items()},
        "median_relative_error": {k: round(float(np.nanmedian(v)), 4)
                                  for k, v in error.items()},
        "median_abs_relative_error": {k: round(float(np.nanmedian(np.abs(v))), 4)
                                      for k, v in error.items()},
        "uncorrected_median_relative_error": {k: round(float(np.median(v)), 4)
                                              for k, v in raw_error.items()},
        "median_interval_half_width": {k: round(float(np.nanmedian(v)), 4)
                                       for k, v in width.items()},
        "not_identified": {k: int(np.sum(np.isnan(v))) for k, v in width.items()},
        "median_log_likelihood_excess_per_frame": round(float(np.median(excess)), 4),
        "seconds_per_fit": round(float(np.median(seconds)), 1),
        "seconds_per_fit_max": round(float(np.max(seconds)), 1),
    }


def whole_swarm(path: Path = TREX) -> dict:
    """The cost of the fit on the real whole-swarm recording, with the default subset."""
    if not path.is_dir():
        return {"skipped": f"no data at {path}"}
    tracks = load_tracks(path, calibration=TREX_CALIBRATION)
    start = time.perf_counter()
    fit = HeadingDynamics(per_animal=False).compute(tracks).result
    wall = time.perf_counter() - start
    return {"seconds_per_fit": round(wall, 1), "animals_in_recording": tracks.n_ids,
            "log_likelihood_excess_per_frame": _rounded(fit.log_likelihood_excess, 3),
            "converged": fit.converged,
            "animals_used": fit.data.animals, "observed_frames": fit.data.observed_frames,
            "segments": fit.data.segments, "not_identified": list(fit.not_identified),
            "swimming_speed_m_s": [_rounded(x, 4) for x in (
                fit.swimming_speed.value, fit.swimming_speed.low, fit.swimming_speed.high)],
            "persistence_time_s": [_rounded(x, 2) for x in (
                fit.persistence_time.value, fit.persistence_time.low,
                fit.persistence_time.high)],
            "notes": list(fit.notes)}


def _rounded(x: float, digits: int) -> float | None:
    return round(x, digits) if math.isfinite(x) else None  # JSON has no NaN


def run(replicates: int = 20, rates: tuple[float, ...] = (10.0, 40.0),
        trex: Path = TREX) -> dict:
    out = {f"{fps:g}_fps": coverage(fps, replicates) for fps in rates}
    out["trex_whole_swarm"] = whole_swarm(trex)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replicates", type=int, default=20)
    parser.add_argument("--fps", type=float, nargs="+", default=[10.0, 40.0])
    parser.add_argument("--trex", type=Path, default=TREX, help="the whole-swarm recording")
    args = parser.parse_args()
    figures = run(args.replicates, tuple(args.fps), args.trex)
    print(json.dumps(figures, indent=2))
    (HERE / "fit.json").write_text(json.dumps(figures, indent=2) + "\n")
    results = HERE / "results.json"
    merged = json.loads(results.read_text()) if results.exists() else {}
    merged["fit"] = figures
    results.write_text(json.dumps(merged, indent=2) + "\n")
