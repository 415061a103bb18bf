"""The dask cluster the apps run their simulations on (`jelly-sim sweep`, the collective fit):
a LocalCluster on this machine by default, or an existing scheduler given by its address.

The LocalCluster is loopback-only: processes of one thread each, scheduler and workers on
127.0.0.1, no dashboard. Each worker runs one task at a time on one core, so the compiled
kernels, OpenMP and BLAS are held to one thread (:data:`WORKER_ENV`). Importing this module
loads neither dask nor numba.
"""

from __future__ import annotations

import os
import signal
import threading

#: One thread per worker process: the workers are the parallelism (numba, OpenMP, BLAS).
#: The resource tracker (started with the workers, so with this environment) does not warn
#: of the semaphores of workers stopped mid-task by a Ctrl-C: it removes them anyway.
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore:resource_tracker:UserWarning"}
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
    # Ctrl-C reaches the whole process group: the workers start with SIGINT ignored (Python
    # then installs no KeyboardInterrupt handler), so that only this process stops them, by
    # closing the cluster, instead of each dying with a traceback of its own.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                            host="127.0.0.1", dashboard_address=None, env=dict(WORKER_ENV),
                            silence_logs=50, **LOOPBACK_HTTP)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def dask_client(scheduler: str | None, workers: int | None):
    """``(client, cluster)``: a dask Client to ``scheduler`` (cluster None), or on a new
    :func:`local_cluster` of ``workers``. The caller closes both."""
    from distributed import Client

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    cluster = local_cluster(workers)
    return Client(cluster), cluster
