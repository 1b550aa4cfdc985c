# Project include for building ROS 2 interface packages against the PyPI wheels, unmodified:
#   cmake -S <package> -B <build> -DCMAKE_PROJECT_INCLUDE=<this file> [-DQUADGRASP_PYTHON_ONLY=ON]
# 1. At the end of the top directory, drops the INTERFACE_INCLUDE_DIRECTORIES of imported targets
#    that do not exist on this machine (the wheels name directories of the machine that built
#    them). No-op on a regular ROS install.
# 2. With QUADGRASP_PYTHON_ONLY, rosidl runs only what rclpy uses: the C generator, the C type
#    supports (Fast DDS and introspection), the type descriptions and the Python generator; the
#    C++ generator and the three C++ type supports are left out of rosidl_generate_interfaces.
#    The type hashes come from the type descriptions and are the same either way. The Fast DDS
#    C type support, C++ code that spends most of its compile time in the same headers, is
#    compiled with those headers precompiled when it has three files or more.
# Switches for measurements only (docs/setup.md): -DQUADGRASP_NO_PCH=ON (no precompiled
# headers), -DQUADGRASP_NO_INTROSPECTION_C=ON (no introspection C type support either).
include(${CMAKE_CURRENT_LIST_DIR}/../../quadgrasp_interfaces/cmake/drop_missing_include_dirs.cmake)
cmake_language(DEFER DIRECTORY ${CMAKE_SOURCE_DIR} CALL quadgrasp_drop_missing_include_dirs)

function(_quadgrasp_precompile_fastrtps_headers)
  set(_target ${PROJECT_NAME}__rosidl_typesupport_fastrtps_c)
  if(NOT TARGET ${_target} OR QUADGRASP_NO_PCH)
    return()
  endif()
  # Precompiling the headers costs about two files' compile time: worth it from three files on
  # (measured: one file 5.1 CPU s without, 7.7 s with; five files 17.2 s without, 13.7 s with).
  get_target_property(_sources ${_target} SOURCES)
  list(FILTER _sources INCLUDE REGEX "\\.cpp$")
  list(LENGTH _sources _count)
  if(_count GREATER_EQUAL 3)
    target_precompile_headers(${_target} PRIVATE
      <cassert> <cstddef> <limits> <string> <fastcdr/Cdr.h>
      <rosidl_typesupport_fastrtps_c/identifier.h>
      <rosidl_typesupport_fastrtps_cpp/message_type_support.h>)
  endif()
endfunction()

if(QUADGRASP_PYTHON_ONLY)
  # The generators register themselves in this list when found (ament_register_extension);
  # a watch takes the C++ ones out again whenever it changes.
  function(_quadgrasp_drop_cpp_generators variable access value)
    if(NOT access STREQUAL "MODIFIED_ACCESS")
      return()
    endif()
    set(_kept "")
    foreach(_extension IN LISTS value)
      if(QUADGRASP_NO_INTROSPECTION_C
         AND _extension MATCHES "^rosidl_typesupport_introspection_c:")
        continue()
      endif()
      if(NOT _extension MATCHES "^rosidl_(generator|typesupport|typesupport_fastrtps|typesupport_introspection)_cpp:")
        list(APPEND _kept "${_extension}")
      endif()
    endforeach()
    if(NOT _kept STREQUAL value)
      set(${variable} "${_kept}" PARENT_SCOPE)
    endif()
  endfunction()
  variable_watch(AMENT_EXTENSIONS_rosidl_generate_idl_interfaces _quadgrasp_drop_cpp_generators)
  cmake_language(DEFER DIRECTORY ${CMAKE_SOURCE_DIR} CALL _quadgrasp_precompile_fastrtps_headers)
endif()
