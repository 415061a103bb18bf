"""Launch-free ROS 2 test helpers: nodes as subprocesses, a test-side probe node, all on this
machine only.

Every process (the pytest process too) runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and a ``ROS_DOMAIN_ID`` of its own test: each test module owns a block of ten domain ids in
10..209 (see ``DOMAIN_BLOCKS``; `jelly-twin-demo` takes one of 210..229), so modules running
in parallel (pytest-xdist) and a demo never see each other's traffic; the ``ros_domain``
fixture (conftest.py beside this file) hands a test
its id. The probe joins the same domain through its own rclpy context
(``rclpy.init(context=..., domain_id=...)``), so one pytest process can hold several.

A helper module, not a test: the ROS tests import it, and so does benchmarks/bench_ros.py.

Nodes are always stopped: `NodeProcess` is a context manager (SIGINT, then SIGTERM, then
SIGKILL, each with a bounded wait) and `Probe` shuts its context down on exit.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Self

# Before rclpy is initialised anywhere in this process.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_STATIC_PEERS"] = ""
os.environ.pop("ROS_LOCALHOST_ONLY", None)

import rclpy
from paths import REPO, SHARED_TRACKING  # noqa: F401 - the ROS tests' paths
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParameters,
)
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from jelly_msgs_py.processes import local_ros_env as ros_env
from jelly_msgs_py.processes import stop_process
from jelly_msgs_py.spin import call_service

#: First domain id of each test module's block of ten.
DOMAIN_BLOCKS = {
    "test_ros_bag": 20,
    "test_ros_web_viewer": 30,
    "bench_soak": 40,
    "test_installed_package": 100,
    "test_ros_sim_node": 110,
    "test_ros_analysis_node": 120,
    "test_ros_bridge_node": 130,
    "test_ros_dashboard": 140,
    "test_ros_twin_demo": 150,
    "test_ros_fit_node": 160,
    "test_ros_forecast_node": 170,
    "test_ros_hardening": 180,
    "bench_forecast": 200,
    "bench_ros": 190,
}


class DomainIds:
    """Hands out the ten domain ids of one module's block, in turn."""

    def __init__(self, module: str) -> None:
        self.base = DOMAIN_BLOCKS[module]
        self.k = 0

    def next(self) -> int:
        if self.k >= 10:
            raise RuntimeError(f"domain block {self.base}..{self.base + 9} exhausted")
        self.k += 1
        return self.base + self.k - 1


class NodeProcess:
    """``python -m module [args] --ros-args [ros_args]`` in its own process, output to a file.

    Use as a context manager; ``stop()`` returns the exit code."""

    def __init__(self, module: str, domain_id: int, ros_args: Sequence[str] = (),
                 args: Sequence[str] = (), cwd: Path = REPO) -> None:
        self.cmd = [sys.executable, "-m", module, *args, "--ros-args", *ros_args]
        self.log = tempfile.NamedTemporaryFile(  # noqa: SIM115 - kept for the process's life
            prefix=module.rsplit(".", 1)[-1] + "-", suffix=".log", delete=False)
        self.proc = subprocess.Popen(self.cmd, env=ros_env(domain_id), cwd=cwd,
                                     stdout=self.log, stderr=subprocess.STDOUT)
        self.returncode: int | None = None

    def output(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return Path(self.log.name).read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 8.0) -> int:
        if self.returncode is not None:
            return self.returncode
        self.returncode = stop_process(self.proc, timeout)
        self.log.close()
        return self.returncode

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
        try:
            os.unlink(self.log.name)
        except OSError:
            pass


class Probe:
    """A test-side node in its own context on ``domain_id``."""

    def __init__(self, domain_id: int, name: str = "probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- spinning ---------------------------------------------------------------------------
    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    # -- topics -----------------------------------------------------------------------------
    def collect(self, msg_type: Any, topic: str, qos: Any,
                transform: Callable[[Any], Any] | None = None) -> list:
        """A list that fills with (receive time, message) as messages arrive."""
        out: list = []

        def cb(msg: Any) -> None:
            out.append((time.monotonic(), transform(msg) if transform else msg))

        self.node.create_subscription(msg_type, topic, cb, qos)
        return out

    def publisher(self, msg_type: Any, topic: str, qos: Any):
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_for_subscribers(self, publisher: Any, count: int = 1, timeout: float = 15.0) -> bool:
        return self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout)

    def publish_until(self, messages: Sequence[tuple[Any, Any]], predicate: Callable[[], bool],
                      timeout: float = 10.0, period: float = 0.5) -> bool:
        """Publish (publisher, message) pairs, in order, every ``period`` s until
        ``predicate()``: best-effort samples sent just after matching can be lost while the
        other side's discovery completes."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for pub, msg in messages:
                pub.publish(msg)
                self.executor.spin_once(timeout_sec=0.01)
            if self.spin_until(predicate, min(period, max(0.0, end - time.monotonic()))):
                return True
        return predicate()

    # -- services ---------------------------------------------------------------------------
    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 15.0) -> Any:
        return call_service(self.node, self.spin_until, srv_type, name, request, timeout)

    def set_parameters(self, node: str, **values: Any) -> list:
        """SetParameters on ``node`` (keys with '.' spelled as '__' are not needed: pass a
        dict via ``set_parameter_dict``). Returns the SetParametersResult list."""
        return self.set_parameter_dict(node, values)

    def set_parameter_dict(self, node: str, values: dict[str, Any]) -> list:
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self.call(SetParameters, f"/{node}/set_parameters", req).results)

    def get_parameters(self, node: str, names: list[str]) -> list:
        req = GetParameters.Request(names=names)
        values = self.call(GetParameters, f"/{node}/get_parameters", req).values
        return [Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, values)]

    def describe_parameters(self, node: str, names: list[str]) -> list:
        req = DescribeParameters.Request(names=names)
        return list(self.call(DescribeParameters, f"/{node}/describe_parameters",
                              req).descriptors)

    def list_parameters(self, node: str) -> list[str]:
        req = ListParameters.Request()
        return list(self.call(ListParameters, f"/{node}/list_parameters", req).result.names)


def wait_for(predicate: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return predicate()
