cmake_minimum_required(VERSION 3.8)
project(cmas_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentState.msg"
  "msg/Surroundings.msg"
  "msg/TrackingError.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)

# colcon test: the messages' tests live with the others, in the repository's tests/msgs
if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(test_msgs "${CMAKE_CURRENT_SOURCE_DIR}/../../../tests/msgs" TIMEOUT 300)
endif()
ament_package()
