<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>quad_ftc_experiment</name>
  <version>0.2.0</version>
  <description>Experiment library of the quad-ftc-hils rig: the multi-node launcher, the MCAP recorder, bag loading and replay, Table 1 metrics and reports, the benchmark helpers.</description>
  <maintainer email="dev@quad-ftc-hils.org">quad-ftc-hils developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>quad_ftc_common</exec_depend>
  <exec_depend>quad_ftc_sim</exec_depend>
  <exec_depend>quad_ftc_control</exec_depend>
  <exec_depend>quad_ftc_fault</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- from PyPI (no rosdep keys on every distribution): rosbags, mcap, mcap-ros2-support; for sweeps
       dask, distributed, pyarrow, tqdm -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
