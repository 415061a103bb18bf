"""`jelly-bag`: record the twin's topics into a rosbag2 bag (MCAP), or play a bag back.

    jelly-bag record --out DIR [--topics T ...] [--clock sim|wall]
    jelly-bag play DIR [--rate R] [--loop] [--topics T ...] [--wait-for-subscribers N]

The options become the parameters of the recorder (`bag_record`) or the player (`bag_play`);
ROS arguments follow ``--ros-args`` as for every node. Exit status 0, or 2 with one line on
stderr for bad input (a bag folder that exists, a missing, empty or corrupt bag, a topic the
bag does not hold).
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from jelly_analysis_node.ros import bag_play, bag_record
from jelly_msgs_py.spin import spin_until_shutdown


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jelly-bag", description=__doc__.split("\n\n")[0],
                                epilog="ROS arguments follow --ros-args.")
    sub = p.add_subparsers(dest="command", required=True, metavar="{record,play}")
    rec = sub.add_parser("record", help="record topics into a new bag folder",
                         description=bag_record.__doc__.split("\n\n")[0])
    rec.add_argument("--out", required=True, metavar="DIR", help="the bag folder to create")
    rec.add_argument("--topics", nargs="+", metavar="TOPIC", default=None,
                     help="record only these (default: every /jelly/* topic, /clock and "
                          "/diagnostics, also those that appear later)")
    rec.add_argument("--clock", choices=("sim", "wall"), default="sim",
                     help="log time: the latest /clock (default) or the system time")
    rec.add_argument("--flush-period", type=float, default=1.0, metavar="S",
                     help="seconds between writes to disk (what a killed recorder can lose; "
                          "default 1)")
    play = sub.add_parser("play", help="republish a bag on its topics, with /clock",
                          description=bag_play.__doc__.split("\n\n")[0])
    play.add_argument("bag", metavar="DIR", help="a rosbag2 folder (or an .mcap file)")
    play.add_argument("--rate", type=float, default=1.0, metavar="R",
                      help="bag seconds per wall second (default 1)")
    play.add_argument("--loop", action="store_true", help="start again at the end")
    play.add_argument("--topics", nargs="+", metavar="TOPIC", default=None,
                      help="play only these (default: all)")
    play.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                      help="start once the publishers have N subscriptions in all (default 0)")
    return p


def _overrides(options: argparse.Namespace) -> list[Parameter]:
    if options.command == "record":
        values: dict[str, Any] = {"out": options.out, "clock": options.clock,
                                  "flush_period": options.flush_period}
    else:
        values = {"bag": options.bag, "rate": options.rate, "loop": options.loop,
                  "wait_for_subscribers": options.wait_for_subscribers}
    if options.topics:
        values["topics"] = list(options.topics)
    return [Parameter(k, value=v) for k, v in values.items()]


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    options = build_parser().parse_args(remove_ros_args(args=argv)[1:])
    overrides = _overrides(options)
    if options.command == "record":
        # rclpy turns SIGINT into a shutdown and then calls Python's handler, whose
        # KeyboardInterrupt could cut a message short in the bag: this handler does nothing.
        signal.signal(signal.SIGINT, lambda *_: None)
        make = lambda: bag_record.RecorderNode(parameter_overrides=overrides)
        return spin_until_shutdown(make, argv, on_close=lambda node: node.close(),
                                   parameters=lambda: bag_record.PARAMETERS)
    make = lambda: bag_play.PlayerNode(parameter_overrides=overrides)
    return spin_until_shutdown(make, argv, parameters=lambda: bag_play.PARAMETERS)


if __name__ == "__main__":
    sys.exit(main())
