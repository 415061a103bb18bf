"""Wall time of the paper's experiments, measured: every sweep file at the paper's settings,
one after the other, on a LocalCluster of this machine (2 workers by default).

    python benchmarks/full_sweeps.py --out results          # ~1.5-2 h on 2 cores
    python benchmarks/full_sweeps.py --out results --only exp2_gamma

Per experiment: the wall time of `jelly-sim sweep` (cluster start-up, every task, gathering
results.nc), the number of tasks, and from results.nc the summed per-task simulation and
analysis times (their ratio to the wall time is the parallel efficiency achieved). Figures
go to benchmarks/full_sweeps.json (merged with earlier entries, so experiments can be timed
separately). Run files are dropped once analysed unless --run-files keep: metrics and
snapshots are kept. A sweep that was partly done before is resumed, and then its time is not the
whole experiment's: the JSON marks it (``tasks_skipped``). `bench_sweep.py` estimates the
same figures in minutes instead of hours.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SWEEPS = ("exp2_gamma", "exp1_eps_phi0", "exp3_behaviours", "exp3_eps_phi0", "exp3_causes",
          "exp1_sphi2_dphi")
TARGET_S = 3600.0


def task_seconds(results: Path) -> dict:
    """Tasks and summed per-task simulate / analyse seconds from a sweep's results.nc."""
    import xarray as xr

    with xr.open_dataset(results) as ds:
        done = ds["done"].values.astype(bool)
        return {"tasks_done": int(done.sum()),
                "task_sim_s": round(float(ds["wall_sim_s"].values[done].sum()), 1),
                "task_analysis_s": round(float(ds["wall_analysis_s"].values[done].sum()), 1)}


def time_sweep(name: str, out: Path, workers: int, run_files: str) -> dict:
    cmd = [str(Path(sys.executable).with_name("jelly-sim")), "sweep", str(HERE.parent / "sweeps"
           / f"{name}.yaml"), "--out", str(out / name), "--workers", str(workers),
           "--run-files", run_files, "--no-progress"]
    load = os.getloadavg()
    started = time.perf_counter()
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"{name}: jelly-sim sweep failed ({proc.returncode}):\n{proc.stderr}")
    skipped = 0
    for line in proc.stderr.splitlines():  # "20 task(s): 4 already done, 16 to run -> ..."
        if "already done" in line:
            skipped = int(line.split(":")[1].split()[0])
    entry = {"wall_s": round(wall, 1), "workers": workers, "tasks_skipped": skipped,
             "load_average_before": [round(x, 2) for x in load],
             "date": time.strftime("%Y-%m-%d %H:%M")}
    entry.update(task_seconds(out / name / "results.nc"))
    busy = entry["task_sim_s"] + entry["task_analysis_s"]
    entry["parallel_efficiency"] = round(busy / (workers * wall), 2) if wall > 0 else None
    return entry


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="folder for the sweeps' results")
    ap.add_argument("--only", nargs="+", choices=SWEEPS, help="time these experiments only")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--run-files", choices=("keep", "drop"), default="drop",
                    help="keep the run files (for analyses that read them) or drop them")
    ap.add_argument("--json", type=Path, default=HERE / "full_sweeps.json")
    args = ap.parse_args(argv)
    figures = json.loads(args.json.read_text()) if args.json.exists() else {}
    for name in args.only or SWEEPS:
        figures[name] = time_sweep(name, args.out, args.workers, args.run_files)
        e = figures[name]
        print(f"{name:16s} {e['wall_s'] / 60:6.1f} min  ({e['tasks_done']} tasks, "
              f"{e['tasks_skipped']} resumed, efficiency {e['parallel_efficiency']})")
        args.json.write_text(json.dumps(figures, indent=1) + "\n")  # keep what is measured
    total = sum(figures[n]["wall_s"] for n in SWEEPS if n in figures)
    figures["all"] = {"wall_s": round(total, 1), "target_s": TARGET_S,
                      "complete": all(n in figures for n in SWEEPS),
                      "under_target": total < TARGET_S}
    args.json.write_text(json.dumps(figures, indent=1) + "\n")
    print(f"{'all':16s} {total / 60:6.1f} min  (target {TARGET_S / 60:.0f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
