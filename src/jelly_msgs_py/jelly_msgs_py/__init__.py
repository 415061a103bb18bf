"""jelly_msgs_py: topic names, QoS profiles and numpy <-> standard ROS 2 message conversions."""
