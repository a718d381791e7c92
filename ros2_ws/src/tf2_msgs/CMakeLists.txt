cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

# The standard tf2_msgs/msg/TFMessage, built from its definition because no tf2_msgs wheel is on
# the package index: its type hash (which covers the full type name and the fields) is the real
# one's, so RViz, Foxglove and ros2 topic echo take cmas's /tf (tests/msgs/test_tf2_msgs.py).
# Only TFMessage: the rest of the real package (TF2Error, FrameGraph, LookupTransform) is unused.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
