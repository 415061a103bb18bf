"""Running a node until it is stopped: the one place that knows rclpy's shutdown quirks."""

from __future__ import annotations

import signal
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def spin_until_shutdown(make_node: Callable[[], Node], args: list[str] | None = None, *,
                        on_close: Callable[[Node], None] | None = None) -> None:
    """Every node's ``main()``, the ros2/demos pattern for Jazzy, whose ``rclpy.init`` is no
    context manager: init rclpy with ``args``, build the node, spin it until SIGINT/SIGTERM
    or an external shutdown, then clean up (``on_close(node)`` first). Exceptions raised while
    building the node propagate after the clean-up."""
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if rclpy.ok():
            raise
        # a take interrupted by the shutdown of the context (SIGINT/SIGTERM): a clean exit
    finally:
        # rclpy also passes SIGINT on to Python, whose KeyboardInterrupt can arrive after the
        # executor has stopped: it must not cut the clean-up short.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if node is not None:
            if on_close is not None:
                on_close(node)
            node.destroy_node()
        rclpy.try_shutdown()


def call_service(node: Node, spin_until: Callable[[Callable[[], bool], float], bool],
                 srv_type, name: str, request, timeout: float):
    """Call a service from a client node that is spun by ``spin_until(predicate, timeout)``;
    TimeoutError if it is not available or does not answer within ``timeout`` s."""
    client = node.create_client(srv_type, name)
    try:
        if not spin_until(client.service_is_ready, timeout):
            raise TimeoutError(f"service {name} not available after {timeout} s")
        future = client.call_async(request)
        if not spin_until(future.done, timeout):
            raise TimeoutError(f"service {name} did not answer within {timeout} s")
        return future.result()
    finally:
        node.destroy_client(client)
