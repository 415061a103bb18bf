"""Node processes on this machine only: their environment and how they are stopped; and the
worker process a node hands its long computations to (`new_worker`, `stop_worker`).

Shared by the demo (`jelly-twin-demo`), the tests and the benchmarks, which all start nodes as
child processes (there is no launch here), and by the nodes with a worker."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
from concurrent.futures import ProcessPoolExecutor


def local_ros_env(domain_id: int) -> dict[str, str]:
    """This process's environment for a node on ``domain_id`` that talks over loopback only
    (LOCALHOST discovery, no static peers), with unbuffered, uncoloured output for log files."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_STATIC_PEERS="", PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the discovery range
    return env


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT (a node's clean shutdown) with ``timeout`` s to exit, then SIGTERM, then SIGKILL;
    returns the exit code."""
    for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        if proc.poll() is not None:
            break
        proc.send_signal(sig)
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            continue
    return proc.wait(5.0)


def new_worker(niceness: int = 0) -> ProcessPoolExecutor:
    """One spawned worker process (a forked one would inherit the ROS context's threads),
    ``niceness`` added to its priority so that it yields the cores to the nodes."""
    return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                               initializer=os.nice if niceness else None,
                               initargs=(niceness,) if niceness else ())


def stop_worker(pool: ProcessPoolExecutor) -> None:
    """Shut the worker down now, a running task with it (the executor alone would wait for
    it: `_processes` is the only handle on its process before Python 3.14)."""
    processes = list((pool._processes or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
