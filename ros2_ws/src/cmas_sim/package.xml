<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cmas_sim</name>
  <version>0.1.0</version>
  <description>The simulator node (lockstep, /clock) and its backends (kinematic unicycles, MuJoCo TurtleBot3 Burgers with encoder odometry), its rates, REP 105 frames on /tf, and the viz node.</description>
  <maintainer email="cmas@example.org">cmas developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cmas_common</exec_depend>
  <exec_depend>cmas_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
