"""The simulation node: a thin ROS 2 adapter over `jelly_sim_node.simulation`."""
