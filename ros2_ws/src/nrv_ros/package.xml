<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nrv_ros</name>
  <version>0.1.0</version>
  <description>NRV ROS layer shared by every node (the ROS 2 contract: topic/service names and QoS, sim-time stamps, node process start-up, heartbeats, the project environment). Depends on no other NRV Python package, so nrv_timers, nrv_sim and nrv_design all may depend on it. The Python code lives at the repository root (symlink nrv_ros -> ../../../nrv_ros).</description>
  <maintainer email="nrv-dev@example.com">NRV developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>nrv_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
