<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nrv_sim</name>
  <version>0.1.0</version>
  <description>NRV simulator: nosetip recovery vehicle (NRV) re-entry physics (nrv_sim core) and the ROS 2 simulator and recorder nodes. The Python code lives at the repository root (symlink nrv_sim -> ../../../nrv_sim).</description>
  <maintainer email="nrv-dev@example.com">NRV developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>nrv_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- floors below nrv_sim: the timer logic (flown offline) and the ROS layer of the nodes.
       nrv_sim never imports nrv_design (no package cycle; the design file's format is nrv_sim.designfile). -->
  <exec_depend>nrv_timers</exec_depend>
  <exec_depend>nrv_ros</exec_depend>
  <!-- Not rosdep keys, installed with pip from the repository's requirements.txt:
       ambiance (US 1976 atmosphere), mcap + mcap-ros2-support + rosbags (the bag library nrv_bag,
       installed by this package). -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
