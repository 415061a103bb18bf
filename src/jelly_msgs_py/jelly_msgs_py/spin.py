"""Running a node until it is stopped: the one place that knows rclpy's shutdown quirks."""

from __future__ import annotations

import signal
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def spin_until_shutdown(make_node: Callable[[], Node], args: list[str] | None = None, *,
                        init: bool = True, on_close: Callable[[Node], None] | None = None) -> None:
    """Init rclpy (unless ``init`` is False), build the node, spin it until SIGINT/SIGTERM or
    an external shutdown, then clean up (``on_close(node)`` first). Exceptions raised while
    building the node propagate after the clean-up."""
    if init:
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
