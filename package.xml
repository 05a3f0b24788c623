<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mcdea_ros</name>
  <version>0.1.0</version>
  <description>Simulator of a magnetically coupled dielectric elastomer actuator (MCDEA) that behaves like the real device on a ROS 2 network: voltage commands in, laser displacement readings out.</description>
  <maintainer email="maintainers@mcdea-sim.invalid">MCDEA simulator maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <!-- launch/mcdea.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- fit's, orbits' and campaign's figures (plot outputs) -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- a pip key of rosdep: mcap-ros2-support and the mcap reader it needs
       (others' recordings read by fit, twin and rerun-convert) -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- From pip, with no rosdep key: rerun-sdk (the Rerun views) and
       threadpoolctl (the twin's algebra on one BLAS thread; without it the
       twin runs on the BLAS's own threads); the campaign extra (dask,
       distributed, xarray, zarr) and lz4 / zstandard (reading others'
       compressed MCAP chunks). setup.py lists them with their versions
       (docs/ros.md); tests/test_package_xml.py checks this list against
       the imports. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
