"""Running a node until it is stopped: the one place that knows rclpy's shutdown quirks."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from jelly_msgs_py.parameters import Spec, StartupError, help_text, reject_unknown
from jelly_msgs_py.qos import SERVICE_QOS


def spin_until_shutdown(make_node: Callable[[], Node], args: list[str] | None = None, *,
                        on_close: Callable[[Node], None] | None = None,
                        parameters: Callable[[], Sequence[Spec]] | None = None,
                        summary: str = "") -> int:
    """Every node's ``main()``, the ros2/demos pattern for Jazzy, whose ``rclpy.init`` is no
    context manager: init rclpy with ``args`` (``sys.argv`` form), build the node, spin it
    until SIGINT/SIGTERM or an external shutdown, then clean up (``on_close(node)`` first).

    Returns the exit status: 0; 2 with one line on stderr if the node cannot start
    (`StartupError`, or a parameter it does not declare: `reject_unknown`). With ``-h`` or
    ``--help`` (outside ``--ros-args``) it prints ``summary`` and the table ``parameters()``
    (`help_text`) and returns 0 without starting ROS. Other exceptions raised while building
    the node propagate after the clean-up."""
    argv = list(sys.argv if args is None else args)
    prog = Path(argv[0]).name if argv else "node"
    if {"-h", "--help"} & set(remove_ros_args(args=argv)[1:]):
        print(help_text(prog, summary, parameters() if parameters is not None else ()))
        return 0
    rclpy.init(args=argv)
    node = None
    try:
        node = make_node()
        reject_unknown(node)
        rclpy.spin(node)
    except StartupError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2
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
    return 0


def call_service(node: Node, spin_until: Callable[[Callable[[], bool], float], bool],
                 srv_type, name: str, request, timeout: float):
    """Call a service from a client node that is spun by ``spin_until(predicate, timeout)``;
    TimeoutError if it is not available or does not answer within ``timeout`` s."""
    client = node.create_client(srv_type, name, qos_profile=SERVICE_QOS)
    try:
        if not spin_until(client.service_is_ready, timeout):
            raise TimeoutError(f"service {name} not available after {timeout} s")
        future = client.call_async(request)
        if not spin_until(future.done, timeout):
            raise TimeoutError(f"service {name} did not answer within {timeout} s")
        return future.result()
    finally:
        node.destroy_client(client)
