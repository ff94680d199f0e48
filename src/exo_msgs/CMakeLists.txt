cmake_minimum_required(VERSION 3.8)
project(exo_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ValveCommand.msg"
  "msg/ControllerState.msg"
  "msg/PlantDiagnostics.msg"
  DEPENDENCIES std_msgs
)

# The PyPI wheels of ROS 2 Jazzy export *__rosidl_generator_py targets whose
# include directories name the wheel builder's machine (/opt/python/...).
# CMake refuses imported targets with missing include directories, so drop
# those entries. On a real ROS 2 install none match and nothing changes.
get_property(_exo_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _exo_imported)
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_dirs)
    set(_kept "")
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^/opt/python/" AND NOT EXISTS "${_dir}")
        continue()
      endif()
      list(APPEND _kept "${_dir}")
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
