"""jelly_msgs_py: topic names, QoS profiles and numpy <-> standard ROS 2 message conversions.

Modules: ``topics`` (names, types, rates; ROS-free), ``qos`` (the profiles), ``conversions``
(agents, grids, tank, metrics and diagnostics <-> messages), ``spin`` (running a node),
``processes`` (node processes on loopback: environment, stopping; ROS-free).
Import them by name (``from jelly_msgs_py import conversions``): ``import jelly_msgs_py``
alone loads no ROS package.
"""
