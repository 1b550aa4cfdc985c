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

# The ROS Jazzy wheels from PyPI ship exported CMake targets whose
# INTERFACE_INCLUDE_DIRECTORIES name directories of the machine that built the wheels
# (e.g. /opt/python/cp311-cp311/...). CMake refuses to generate with such non-existent
# include directories. Drop exactly those entries from the imported targets (generator
# expressions are kept). On a regular ROS install every directory exists and nothing changes.
function(quadgrasp_drop_missing_include_dirs)
  get_directory_property(_targets IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_dropped "")
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      else()
        list(APPEND _dropped "${_dir}")
      endif()
    endforeach()
    if(_dropped)
      message(STATUS "quadgrasp: dropping missing include dirs of ${_target}: ${_dropped}")
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()
quadgrasp_drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
