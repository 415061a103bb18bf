"""jelly_sim_node: the ABP-jellyfish model (ROS-free numerics) and the simulation node."""

__version__ = "0.1.0"
