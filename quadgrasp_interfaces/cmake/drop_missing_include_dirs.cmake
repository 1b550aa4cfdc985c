# The ROS Jazzy wheels from PyPI ship exported CMake targets whose
# INTERFACE_INCLUDE_DIRECTORIES name directories of the machine that built the wheels
# (e.g. /opt/python/cp311-cp311/...). CMake refuses to generate with such non-existent
# include directories. quadgrasp_drop_missing_include_dirs() drops exactly those entries from
# the imported targets of the calling directory (generator expressions are kept). On a regular
# ROS install every directory exists and nothing changes. Included by this package's
# CMakeLists.txt and by scripts/cmake/ros_interfaces.cmake (for unmodified upstream packages).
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
