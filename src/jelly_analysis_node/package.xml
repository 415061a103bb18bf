<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>jelly_analysis_node</name>
  <version>0.1.0</version>
  <description>Jelly twin: swarm statistics, readers for real tracking files (TRex, idtracker.ai, FastTrack, SLEAP, CSV/MOT) with calibration, the run-file layout, the paper's figures and the rerun views (all without the simulator), and the analysis, bridge and dashboard nodes.</description>
  <maintainer email="maintainers@users.noreply.jellytwin.example">jelly-twin maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>jelly_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-xarray</exec_depend>
  <exec_depend>python3-netcdf4</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- not in rosdep: pip install numba pykdtree rerun-sdk lazy-loader rosbags mcap (the repo's pyproject.toml has them all) -->
  <exec_depend>python3-numba</exec_depend>
  <!-- only for SLEAP analysis .h5 files; imported on demand -->
  <exec_depend>python3-h5py</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
