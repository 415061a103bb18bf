"""Ensemble forecasts of the swarm: what one costs, and their skill on the real recording and
on a synthetic truth (issue 19, part 3).

The recording: the whole TRex swarm (~900 sunbleak in the 3 m tank; the package's 50 s at
10 fps, jelly_analysis_node.data.TREX_SWARM, in the coordinates of its twin
config/fit_trex_sunbleak.yaml).

(a) Cost. An 8-member 30 s forecast of the whole swarm from one of its frames, the uncalibrated ensemble
    with 8 and with 4 members: wall seconds in one process (the node's worker; the first
    call of a process also loads the compiled kernels) and the simulator's cost per
    agent-step in it. Then the sim node at real time on the same twin, beside the bridge
    replaying the recording (looped) and, after ``--quiet-seconds``, a forecast node: the
    sim node's achieved real-time factor without and with the forecasts running.
(b) Skill on the real recording: 30 s forecasts from t0 = 1, 2, ..., 19 s (the recording
    spans 49.9 s), 8 members each, of the calibrated twin against
    persistence and against the uncalibrated twin (the embedded defaults' model
    coefficients in the same tank); R_c by the fit's rule on each t0 frame. Per metric: the
    skill of the mean CRPS over the forecasts (`scores.aggregate_skill`), the median of the
    forecasts' own skills, and how many of them the calibrated twin won.
(c) Skill on synthetic truth: the unit test's tank, bigger: 300 agents spreading from a
    4 m box in a 20 m tank (V0 0.3 m/s, D_theta 2.5 rad^2/s^3 against the base's 0.15 and
    0.1), observed at 10 fps with 1 cm noise and 2 % of the points lost, three recordings;
    10 s forecasts from ten frames each, 8 members.

    python benchmarks/bench_forecast.py [--parts cost realtime skill_trex skill_synthetic]
    (prints, writes benchmarks/forecast.json and the "forecast" entry of
    benchmarks/results.json; parts not run keep their figures)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent / "tests" / "ros"), str(HERE.parent / "tests")]

from jelly_analysis_node import load_tracks
from jelly_analysis_node.data import TREX_SWARM, TREX_SWARM_TWIN_CALIBRATION
from jelly_sim_node import load_config
from jelly_sim_node.data import TREX_SWARM_TWIN
from jelly_sim_node.twin.assimilation import ObservedMotion
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import simulate_tracks
from jelly_sim_node.twin.forecast import ensemble_forecast, uncalibrated_config
from jelly_sim_node.twin.scores import SCORED, aggregate_skill, score_forecast

TWIN = TREX_SWARM_TWIN
HORIZON, MEMBERS = 30.0, 8
MOTION_WINDOW = 1.0  # [s]
SYNTHETIC_T0S = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0)


def _rounded(x: float, digits: int = 4) -> float | None:
    return round(float(x), digits) if math.isfinite(x) else None  # JSON has no NaN


def observed_frames(tracks):
    """The positions, and a function giving the frame nearest to a time t0, its time, and
    headings and turning rates from the last motion window."""
    positions = tracks.positions

    def at(t0: float):
        k0 = round(t0 * tracks.fps)
        motion = ObservedMotion(MOTION_WINDOW)
        for k in range(max(0, k0 - math.ceil(MOTION_WINDOW * tracks.fps)), k0 + 1):
            motion.add(tracks.time[k], tracks.ids, positions[k])
        theta, rate = motion.motion(tracks.ids)
        return k0, float(tracks.time[k0]), theta, rate

    return positions, at


def outcome(tracks, positions, forecast) -> np.ndarray:
    """The first frame at or after the forecast's valid time."""
    return positions[np.searchsorted(tracks.time, forecast.valid_at - 1e-9)]


def forecast_run(cfg, base, positions, at, t0: float, horizon: float, members: int,
                 uncalibrated_members: int | None = None):
    k0, time_k0, theta, rate = at(t0)
    return ensemble_forecast(cfg, base, positions[k0], theta, rate, horizon=horizon,
                             members=members, seed=0, t0=time_k0,
                             uncalibrated_members=uncalibrated_members)


def cost(tracks) -> dict:
    cfg = load_config(TWIN)
    base = uncalibrated_config(cfg, load_config())
    positions, at = observed_frames(tracks)
    out = {"agents": None, "horizon_s": HORIZON, "members": MEMBERS, "dt_s": cfg.run.dt,
           "threads": 1}
    first = time.perf_counter()
    forecast_run(cfg, base, positions, at, 1.0, 1.0, 1)
    out["first_call_1_member_1s_wall_s"] = round(time.perf_counter() - first, 2)
    for uncalibrated in (MEMBERS, MEMBERS // 2):
        walls, cpu = [], []
        for _ in range(2):
            f = forecast_run(cfg, base, positions, at, 1.0, HORIZON, MEMBERS, uncalibrated)
            walls.append(f.wall_seconds)
            cpu.append(f.cpu_seconds)
        steps = round(HORIZON / cfg.run.dt)
        runs = MEMBERS + uncalibrated
        out["agents"] = f.n_agents
        out[f"{MEMBERS}_plus_{uncalibrated}_wall_s"] = round(min(walls), 2)
        out[f"{MEMBERS}_plus_{uncalibrated}_cpu_s"] = round(cpu[int(np.argmin(walls))], 2)
        out[f"{MEMBERS}_plus_{uncalibrated}_ns_per_agent_step"] = round(
            1e9 * min(walls) / (runs * steps * f.n_agents), 1)
        print(f"  {MEMBERS} + {uncalibrated} members, {HORIZON:g} s, N = {f.n_agents}: "
              f"{min(walls):.2f} s (of {', '.join(f'{w:.2f}' for w in walls)})", flush=True)
    out["load_average_1min"] = round(os.getloadavg()[0], 2)
    return out


def skill_real(tracks, t0s: list[float]) -> dict:
    cfg = load_config(TWIN)
    base = uncalibrated_config(cfg, load_config())
    positions, at = observed_frames(tracks)
    scored, radii, walls, agents = [], [], [], []
    for t0 in t0s:
        f = forecast_run(cfg, base, positions, at, t0, HORIZON, MEMBERS)
        later = outcome(tracks, positions, f)
        scored.append(score_forecast(f, f.metrics_of(later)))
        radii.append(f.cluster_radius)
        walls.append(f.wall_seconds)
        agents.append((f.n_agents, int(np.isfinite(later).all(axis=1).sum())))
        s = scored[-1]
        print(f"  t0 {t0:4.1f} s: " + ", ".join(
            f"{m} {s[f'{m}_skill_persistence']:+.2f}/{s[f'{m}_skill_uncalibrated']:+.2f}"
            for m in ("R", "mean_nearest_distance", "density")) + f" ({f.wall_seconds:.1f} s)",
            flush=True)
    return {"t0_s": t0s, "horizon_s": HORIZON, "members": MEMBERS,
            "cluster_radius_m": [round(min(radii), 4), round(max(radii), 4)],
            "agents_t0_and_outcome": [[min(a for a, _ in agents), max(a for a, _ in agents)],
                                      [min(b for _, b in agents), max(b for _, b in agents)]],
            "seconds_per_forecast": round(statistics.median(walls), 2),
            **skill_table(scored)}


def skill_table(scored: list[dict]) -> dict:
    total = aggregate_skill(scored)
    out = {}
    for m in SCORED:
        entry = {"mean_crps": _rounded(total[f"{m}_crps"], 5),
                 "mean_crps_persistence": _rounded(total[f"{m}_crps_persistence"], 5),
                 "mean_crps_uncalibrated": _rounded(total[f"{m}_crps_uncalibrated"], 5)}
        for ref in ("persistence", "uncalibrated"):
            each = np.array([s[f"{m}_skill_{ref}"] for s in scored])
            entry[f"skill_{ref}"] = _rounded(total[f"{m}_skill_{ref}"], 3)
            entry[f"median_skill_{ref}"] = _rounded(float(np.nanmedian(each)), 3)
            entry[f"wins_{ref}"] = f"{int(np.sum(each > 0))}/{len(each)}"
        out[m] = entry
    return {"skill": out}


def skill_synthetic(seeds=(11, 12, 13), t0s=SYNTHETIC_T0S, horizon: float = 10.0) -> dict:
    base = load_config(overrides={"agents.n": 300, "agents.init_box": 4.0, "tank.size": 20.0,
                                  "tank.cells": 41, "signaling.eps_phi0": 0.0,
                                  "flow.kind": "none"})
    truth = base.updated({"swimming.v0": 0.3, "noise.d_theta": 2.5})
    uncalibrated = uncalibrated_config(truth, base)
    scored, per_seed = [], {}
    for seed in seeds:
        tracks = tracked(simulate_tracks(truth, 10.0, max(t0s) + horizon + 0.5, seed=seed),
                         noise=0.01, missing=0.02, swaps=0, seed=seed)
        positions, at = observed_frames(tracks)
        here = []
        for t0 in t0s:
            f = forecast_run(truth, uncalibrated, positions, at, float(t0), horizon, MEMBERS)
            here.append(score_forecast(f, f.metrics_of(outcome(tracks, positions, f))))
        total = aggregate_skill(here)
        per_seed[str(seed)] = {m: _rounded(total[f"{m}_skill_uncalibrated"], 3)
                               for m in SCORED}
        print(f"  truth seed {seed}: skill vs uncalibrated {per_seed[str(seed)]}", flush=True)
        scored += here
    return {"agents": 300, "tank_m": 20.0, "truth": {"v0": 0.3, "d_theta": 2.5},
            "base": {"v0": 0.15, "d_theta": 0.1}, "horizon_s": horizon, "members": MEMBERS,
            "t0_s": [float(t) for t in t0s], "recordings": len(seeds),
            "skill_vs_uncalibrated_per_recording": per_seed, **skill_table(scored)}


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process and of its children alive now (Linux /proc)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return 0.0
    own = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return own + sum(cpu_seconds(int(c)) for c in children)


def machine_busy_seconds() -> float:
    """CPU seconds spent by every core of the machine, all processes (/proc/stat)."""
    user, nice, system, _idle, _iowait, irq, softirq = map(
        int, Path("/proc/stat").read_text().split("\n")[0].split()[1:8])
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


def realtime_beside_forecasts(quiet: float = 20.0, busy: float = 60.0) -> dict:
    """The sim node's achieved real-time factor on the TRex twin with the bridge replaying
    the recording, before and after a forecast node joins."""
    from diagnostic_msgs.msg import DiagnosticArray
    from ros_helpers import DomainIds, NodeProcess, Probe

    from jelly_msgs_py import qos, reports, topics

    domain = DomainIds("bench_forecast").next()
    with NodeProcess("jelly_sim_node.ros.sim_node", domain,
                     ["-p", f"config_file:={TWIN}", "-p", "real_time_factor:=1.0"]) as sim, \
            NodeProcess("jelly_analysis_node.ros.bridge_node", domain,
                        ["-p", f"source:={TREX_SWARM}", "-p",
                         f"calibration_file:={TREX_SWARM_TWIN_CALIBRATION}", "-p", "loop:=true",
                         "-p", "publish_poses:=false"]) as bridge, Probe(domain) as probe:
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)

        def values(prefix: str, since: float) -> list[dict[str, str]]:
            return [reports.diagnostic_values(s) for t, m in diag if t >= since
                    for s in m.status if s.name.startswith(prefix)]

        probe.spin_until(lambda: values("jelly_bridge_node", 0.0), 60.0)
        start = time.monotonic()
        probe.spin_for(quiet)
        alone = values("jelly_sim_node", start + 2.0)
        with NodeProcess("jelly_sim_node.ros.forecast_node", domain,
                         ["-p", f"config_file:={TWIN}"]) as forecasts:
            joined = time.monotonic()
            probe.spin_for(10.0)  # start-up and the worker's imports left out
            processes = {"sim_node": sim.proc.pid, "bridge_node": bridge.proc.pid,
                         "forecast_node_and_worker": forecasts.proc.pid}
            before = {k: cpu_seconds(p) for k, p in processes.items()}
            probe_cpu = time.process_time()  # this process alone, not its node children
            machine, wall = machine_busy_seconds(), time.monotonic()
            probe.spin_for(busy - 10.0)
            wall = time.monotonic() - wall
            cores = {k: round((cpu_seconds(p) - before[k]) / wall, 2)
                     for k, p in processes.items()}
            cores["this_probe"] = round((time.process_time() - probe_cpu) / wall, 2)
            cores["whole_machine"] = round((machine_busy_seconds() - machine) / wall, 2)
            beside = values("jelly_sim_node", joined + 2.0)
            node = values("jelly_forecast_node", joined)
            log = forecasts.output()
    rtf = lambda rows: np.array([float(v["achieved_real_time_factor"]) for v in rows])
    last = node[-1] if node else {}
    out = {"sim_node": f"config/fit_trex_sunbleak.yaml ({load_config(TWIN).agents.n} agents) "
                       "at real_time_factor 1, the bridge replaying the recording"}
    for name, rows in (("alone", alone), ("beside_forecasts", beside)):
        x = rtf(rows)
        out |= {f"{name}_rtf_min": _rounded(x.min(), 3),
                f"{name}_rtf_p10": _rounded(np.percentile(x, 10), 3),
                f"{name}_rtf_median": _rounded(np.median(x), 3),
                f"{name}_seconds_below_0.9": int((x < 0.9).sum())}
    return out | {
        "overruns_beside": int(values("jelly_sim_node", joined)[-1]["overruns"]),
        "seconds_with_forecast_node": busy,
        "cores_used_beside_forecasts": cores,
        "forecasts": {k: last.get(k) for k in ("forecasts_issued", "forecasts_published",
                                               "forecasts_scored", "forecasts_skipped_busy",
                                               "forecasts_failed", "worker_wall_s",
                                               "worker_cpu_s")},
        "forecast_node_log_tail": log.strip().splitlines()[-2:] if log.strip() else [],
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


PARTS = ("cost", "realtime", "skill_trex", "skill_synthetic")


def run(parts: tuple[str, ...] = PARTS) -> dict:
    """The figures of ``parts`` (all by default; "realtime" goes with "cost")."""
    out: dict = {}
    tracks = load_tracks(TREX_SWARM, calibration=TREX_SWARM_TWIN_CALIBRATION)
    if "cost" in parts:
        print("(a) cost of a forecast", flush=True)
        out["cost_trex"] = cost(tracks)
        if "realtime" in parts:
            print("    the sim node's real-time factor beside the forecasts", flush=True)
            out["cost_trex"]["realtime"] = realtime_beside_forecasts()
    if "skill_trex" in parts:
        print("(b) skill on the TRex recording (skill vs persistence/uncalibrated)", flush=True)
        out["skill_trex"] = skill_real(tracks, [float(t) for t in range(1, 20)])
    if "skill_synthetic" in parts:
        print("(c) skill on synthetic truth", flush=True)
        out["skill_synthetic"] = skill_synthetic()
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS),
                        help="what to measure (default all); the others keep their figures")
    args = parser.parse_args()
    figures = run(tuple(args.parts))
    print(json.dumps(figures, indent=2))
    results = HERE / "results.json"
    merged = json.loads(results.read_text()) if results.exists() else {}
    merged["forecast"] = {**merged.get("forecast", {}), **figures}
    (HERE / "forecast.json").write_text(json.dumps(merged["forecast"], indent=2) + "\n")
    results.write_text(json.dumps(merged, indent=2) + "\n")
