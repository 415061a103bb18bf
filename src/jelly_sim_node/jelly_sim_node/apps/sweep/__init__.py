"""Parameter sweeps on dask.distributed: ``jelly-sim sweep SWEEP.yaml --out DIR``.

A sweep file names a base config, fixed overrides, a grid of values per swept key, the number
of runs M per point and the duration. Every (point, run) is one task: simulate the run to a
NetCDF run file, analyse it (:mod:`jelly_analysis_node.analyze`) and write its metrics file,
both as soon as the task finishes. At the end the results of every point are gathered into
``DIR/results.nc`` with dims (swept axes..., run, time) plus the window statistics, the
extremes and swarm snapshots, which ``jelly-sim figures`` draws. A sweep resumes where it
stopped.

Modules, each one concern:

- :mod:`.spec`: the sweep file's schema and validation;
- :mod:`.plan`: the resolved :class:`Sweep`: base config, points, seeds, tasks;
- :mod:`.tasks`: one task: its seed, its status on disk, running it, reading its files back;
- :mod:`.aggregate`: the output layout and ``results.nc``;
- :mod:`.cluster`: :func:`run_sweep` on the dask client of
  :mod:`jelly_sim_node.dask_cluster`;
- :mod:`.command`: the command line.

Importing the package loads neither dask nor numba: a worker imports it to unpickle a task,
and :func:`run_task` sets the worker's thread counts before numba is loaded.
"""

from jelly_sim_node.apps.sweep.aggregate import aggregate
from jelly_sim_node.apps.sweep.cluster import SweepReport, run_sweep
from jelly_sim_node.apps.sweep.command import add_arguments, cmd_sweep, main, register_cli
from jelly_sim_node.apps.sweep.plan import Point, Sweep, load_sweep, parse_sweep
from jelly_sim_node.apps.sweep.spec import Analysis, Axis, SweepError
from jelly_sim_node.apps.sweep.tasks import (
    Task,
    read_task_file,
    run_task,
    task_seed,
    task_status,
)
from jelly_sim_node.dask_cluster import LOOPBACK_HTTP, WORKER_ENV, local_cluster

__all__ = [
    "LOOPBACK_HTTP", "WORKER_ENV", "Analysis", "Axis", "Point", "Sweep", "SweepError",
    "SweepReport", "Task", "add_arguments", "aggregate", "cmd_sweep", "load_sweep",
    "local_cluster", "main", "parse_sweep", "read_task_file", "register_cli", "run_sweep",
    "run_task", "task_seed", "task_status",
]
