"""Node processes on this machine only: their environment and how they are stopped.

Shared by the demo (`jelly-twin-demo`), the tests and the benchmarks, which all start nodes as
child processes (there is no launch here)."""

from __future__ import annotations

import os
import signal
import subprocess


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
