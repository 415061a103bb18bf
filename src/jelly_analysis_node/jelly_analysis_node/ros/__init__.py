"""The analysis, bridge and dashboard nodes: thin ROS 2 adapters over the analysis library."""
