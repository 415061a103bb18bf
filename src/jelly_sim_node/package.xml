<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>jelly_sim_node</name>
  <version>0.1.0</version>
  <description>Jelly twin: the ABP-jellyfish swarm model (ROS-free numerics: grid, model, stochastic Heun, tracer, flow), its simulation loop and run files, the simulation node, the jelly-sim command line (runs, flows, sweeps, analysis, figures) and the launch-free twin demo.</description>
  <maintainer email="maintainers@users.noreply.jellytwin.example">jelly-twin maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>jelly_msgs_py</exec_depend>
  <exec_depend>jelly_analysis_node</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-netcdf4</exec_depend>
  <exec_depend>python3-xarray</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- not in rosdep: pip install numba rerun-sdk (the repo's pyproject.toml has them all) -->
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
