"""The dask cluster the apps run their simulations on (`jelly-sim sweep`, the collective fit):
a LocalCluster on this machine by default, or an existing scheduler given by its address.

The LocalCluster is loopback-only: processes of one thread each, scheduler and workers on
127.0.0.1, no dashboard. Each worker runs one task at a time on one core, so the compiled
kernels, OpenMP and BLAS are held to one thread (:data:`WORKER_ENV`). Importing this module
loads neither dask nor numba.
"""

from __future__ import annotations

import os

#: One thread per worker process: the workers are the parallelism (numba, OpenMP, BLAS).
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}
#: No dashboard; the scheduler's small HTTP server (health routes) on a free loopback port
#: (dask would otherwise try 8787 first).
LOOPBACK_HTTP = {"scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"}}


def set_worker_env() -> None:
    """Apply :data:`WORKER_ENV` to this process where not set already. A worker of a remote
    cluster starts without it: a task calls this before numba is first imported."""
    for key, value in WORKER_ENV.items():
        os.environ.setdefault(key, value)


def local_cluster(workers: int | None = None):
    """A dask LocalCluster on 127.0.0.1: ``workers`` processes (default: the CPU count) of one
    thread each, with :data:`WORKER_ENV`, no dashboard. The caller closes it."""
    from distributed import LocalCluster

    set_worker_env()  # inherited by the spawned worker processes too
    n = workers if workers else max(1, os.cpu_count() or 1)
    return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address=None, env=dict(WORKER_ENV), silence_logs=50,
                        **LOOPBACK_HTTP)


def dask_client(scheduler: str | None, workers: int | None):
    """``(client, cluster)``: a dask Client to ``scheduler`` (cluster None), or on a new
    :func:`local_cluster` of ``workers``. The caller closes both."""
    from distributed import Client

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    cluster = local_cluster(workers)
    return Client(cluster), cluster
