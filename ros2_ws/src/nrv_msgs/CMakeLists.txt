cmake_minimum_required(VERSION 3.8)
project(nrv_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VehicleState.msg"
  "msg/TimerSettings.msg"
  "msg/TimerStatus.msg"
  "msg/TimerCommand.msg"
  "msg/FlightEvent.msg"
  "msg/FlightSummary.msg"
  "srv/LoadTimerSettings.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

# Workaround for the ROS 2 Jazzy PyPI wheels (see the project notes on ROS 2 from PyPI):
# their exported rosidl_generator_py targets (std_msgs, builtin_interfaces, service_msgs, ...)
# carry include directories of the machine the wheels were built on
# (/opt/python/cp311-cp311/include/python3.11, .../numpy/_core/include), and CMake refuses
# non-existent INTERFACE_INCLUDE_DIRECTORIES at generate time. Keep only the entries that
# exist here. It runs after rosidl_generate_interfaces() so that it also sees the targets the
# generators imported (service_msgs for services). On a regular ROS 2 install all entries
# exist and this changes nothing.
function(nrv_prune_missing_include_dirs)
  set(_targets
    std_msgs::std_msgs__rosidl_generator_py
    builtin_interfaces::builtin_interfaces__rosidl_generator_py
    service_msgs::service_msgs__rosidl_generator_py)
  if(NOT CMAKE_VERSION VERSION_LESS 3.21)
    get_directory_property(_imported IMPORTED_TARGETS)
    list(APPEND _targets ${_imported})
  endif()
  list(REMOVE_DUPLICATES _targets)
  foreach(_target IN LISTS _targets)
    if(NOT TARGET ${_target})
      continue()
    endif()
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_changed FALSE)
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      else()
        set(_changed TRUE)
      endif()
    endforeach()
    if(_changed)
      message(STATUS "nrv_msgs: dropping non-existent include dirs of ${_target}")
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()
nrv_prune_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
