cmake_minimum_required(VERSION 3.8)
project(quadgrasp_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "srv/PlanGrasps.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs sensor_msgs shape_msgs std_msgs
)

# Drop the non-existent include directories of the PyPI wheels' imported targets (see there).
include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/drop_missing_include_dirs.cmake)
quadgrasp_drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
