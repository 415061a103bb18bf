"""The simulation node (`sim_node`), a thin ROS 2 adapter over `jelly_sim_node.simulation`, and
its parameter bridge (`parameters`: ROS parameters <-> `params.Config`)."""
