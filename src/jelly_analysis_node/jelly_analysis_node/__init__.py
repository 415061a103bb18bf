"""jelly_analysis_node: swarm statistics (ROS-free), tracking-file readers and the analysis
and bridge nodes."""
