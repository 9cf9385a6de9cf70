<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nrv_design</name>
  <version>0.1.0</version>
  <description>NRV timer-settings design (worst-case optimiser) and the ROS 2 design node. The Python code lives at the repository root (symlink nrv_design -> ../../../nrv_design).</description>
  <maintainer email="nrv-dev@example.com">NRV developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>nrv_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the floors below: flight physics + design-file format, timer logic, the ROS layer -->
  <exec_depend>nrv_sim</exec_depend>
  <exec_depend>nrv_timers</exec_depend>
  <exec_depend>nrv_ros</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
