<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cmas_leader</name>
  <version>0.1.0</version>
  <description>The leader: references, tracking error, qLPV model, Theorem 1 LMI synthesis, certified gain files, convex and Kanayama laws, and the leader node.</description>
  <maintainer email="cmas@example.org">cmas developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cmas_common</exec_depend>
  <exec_depend>cmas_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-cvxpy-pip</exec_depend>
  <exec_depend>python3-clarabel-pip</exec_depend>
  <exec_depend>python3-scs-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
