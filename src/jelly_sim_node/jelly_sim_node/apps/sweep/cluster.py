"""Running a sweep's tasks on dask.distributed: the client, the submission of every unfinished
task, the failure report, and the gathering of the results at the end.

By default a LocalCluster on this machine (:mod:`jelly_sim_node.dask_cluster`);
``--scheduler ADDRESS`` uses an existing dask scheduler instead.
Tasks read their configs from the task itself but write their files into DIR on the worker,
so workers of a remote cluster must share DIR's file system. Tasks run in any order; a failed
task is reported with its parameters and the others go on.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time as wallclock
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jelly_sim_node.apps.sweep.aggregate import aggregate
from jelly_sim_node.apps.sweep.plan import Sweep
from jelly_sim_node.apps.sweep.spec import SweepError
from jelly_sim_node.apps.sweep.tasks import Task, format_value, run_task, task_status
from jelly_sim_node.dask_cluster import dask_client
from jelly_sim_node.io.output_files import staged


@dataclass
class SweepReport:
    """What :func:`run_sweep` did: task counts, each finished and each failed task."""

    total: int
    skipped: int
    completed: list[dict[str, Any]]  # run_task's summaries
    failed: list[dict[str, Any]]  # point, run, seed, params, error, traceback
    results: Path | None
    wall_s: float

    @property
    def ok(self) -> bool:
        return not self.failed


def _prepare_out(sweep: Sweep, out: Path, tasks: list[Task]) -> None:
    """Create ``out`` and write sweep.json; refuse a folder that holds another sweep."""
    out.mkdir(parents=True, exist_ok=True)
    info = out / "sweep.json"
    if info.exists():
        try:
            previous = json.loads(info.read_text())
        except ValueError:
            previous = {}
        if previous.get("name") not in (None, sweep.name) or bool(
                previous.get("quick")) != sweep.quick:
            raise SweepError(
                f"{out} holds the sweep '{previous.get('name')}'"
                f"{' (quick)' if previous.get('quick') else ''}, not '{sweep.name}'"
                f"{' (quick)' if sweep.quick else ''}: choose another --out")
    table = [{"point": t.point, "run": t.run, "seed": t.seed, "params": t.params,
              "run_file": os.path.relpath(t.run_file, out),
              "metrics_file": os.path.relpath(t.metrics_file, out)} for t in tasks]
    with staged({"sweep": info}) as part:
        part["sweep"].write_text(json.dumps({**sweep.to_dict(), "tasks": table}, indent=1)
                                 + "\n")


def run_sweep(sweep: Sweep, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, client=None, progress: bool = True,
              log: Callable[[str], None] | None = None,
              point_files: bool = False) -> SweepReport:
    """Run every unfinished task of ``sweep`` on dask and aggregate the results.

    Args:
        out: output folder (created; resumed if it holds this sweep).
        scheduler: address of an existing dask scheduler; default a new LocalCluster.
        workers: workers of the LocalCluster (default: the number of CPUs).
        client: an existing ``distributed.Client`` (overrides ``scheduler``).
        point_files: also write each point's ensemble metrics file (see :func:`aggregate`).
    Tasks run in any order; a failure is reported (``report.failed``, ``failures.json``)
    and the others go on."""
    from distributed import as_completed
    from tqdm import tqdm

    out = Path(out).resolve()  # workers may not share this process's working directory
    log = log or (lambda line: print(line, file=sys.stderr))
    started = wallclock.perf_counter()
    tasks = sweep.tasks(out)
    _prepare_out(sweep, out, tasks)
    for stale in out.glob("runs/*/*.partial*"):  # left by a killed task: never looks done
        stale.unlink(missing_ok=True)
    todo = [t for t in tasks if task_status(t) != "done"]
    skipped = len(tasks) - len(todo)
    log(sweep.summary())
    log(f"{len(tasks)} task(s): {skipped} already done, {len(todo)} to run -> {out}")
    completed: list[dict[str, Any]] = []
    failed: list[dict[str, Any]] = []
    owned, own_client = None, client is None
    interrupted = False
    if todo:
        if client is None:
            client, owned = dask_client(scheduler, workers)
        try:
            futures = {}
            tag = hashlib.sha256(f"{sweep.entropy} {out}".encode()).hexdigest()[:10]
            for t in todo:  # keys unique per sweep and output folder
                key = f"jelly-{sweep.name}-{tag}-p{t.point}-r{t.run}"
                futures[client.submit(run_task, t, key=key, pure=False, retries=0)] = t
            bar = tqdm(total=len(todo), unit="task", desc=sweep.name, disable=not progress,
                       file=sys.stderr)
            try:
                for future in as_completed(futures):
                    t = futures[future]
                    if future.status == "finished":
                        completed.append(future.result())
                    else:
                        exc = future.exception()
                        tb = "".join(traceback.format_exception(
                            type(exc), exc, future.traceback())) if exc else ""
                        entry = {"point": t.point, "run": t.run, "seed": t.seed,
                                 "params": t.params, "error": f"{type(exc).__name__}: {exc}",
                                 "traceback": tb}
                        failed.append(entry)
                        bar.write(f"FAILED {t.describe()}: {entry['error']}", file=sys.stderr)
                    future.release()
                    bar.update(1)
            finally:
                bar.close()
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            if own_client:
                client.close()
            if owned is not None:
                owned.close()
            if interrupted:  # the files tell: a task may finish before its result is read
                done = sum(task_status(t) == "done" for t in todo)
                log(f"interrupted: {done} of {len(todo)} task(s) finished now, {skipped} "
                    "before; run the same command again to resume")
    failures = out / "failures.json"
    if failed:
        failures.write_text(json.dumps(failed, indent=1, default=str) + "\n")
        log(f"{len(failed)} task(s) failed (details in {failures}):")
        for f in failed:
            shown = ", ".join(f"{k}={format_value(v)}" for k, v in f["params"].items())
            log(f"  point {f['point']} ({shown}) run {f['run']} seed {f['seed']}: {f['error']}")
    else:
        failures.unlink(missing_ok=True)
    results = None
    try:
        results = aggregate(sweep, out, log, point_files=point_files)
    except SweepError as err:
        log(f"no results: {err}")
    return SweepReport(len(tasks), skipped, completed, failed, results,
                       wallclock.perf_counter() - started)
