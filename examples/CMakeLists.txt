find_package(CLI11 QUIET)
find_package(nlohmann_json 3 QUIET)
find_package(Threads REQUIRED)
if(NOT CLI11_FOUND OR NOT nlohmann_json_FOUND OR NOT TARGET presentpostures::metrics)
  message(WARNING "presentpostures: the command-line program needs CLI11, nlohmann-json and nanoflann "
                  "(Debian libcli11-dev nlohmann-json3-dev libnanoflann-dev): not built")
  return()
endif()

# The presentpostures command-line program: main.cpp plus one file per subcommand.
add_executable(presentpostures_cli
  presentpostures/main.cpp
  presentpostures/cmd_info.cpp
  presentpostures/cmd_kinect.cpp
  presentpostures/cmd_listen.cpp
  presentpostures/cmd_calibrate.cpp
  presentpostures/cmd_evaluate.cpp
  presentpostures/cmd_metrics.cpp
  presentpostures/cmd_resample.cpp
  presentpostures/cmd_pattern.cpp
  presentpostures/cmd_receive.cpp
  presentpostures/cmd_replay.cpp
  presentpostures/cmd_send.cpp
  presentpostures/cmd_simulate.cpp
  presentpostures/cmd_sync.cpp)
set_target_properties(presentpostures_cli PROPERTIES OUTPUT_NAME presentpostures)
target_include_directories(presentpostures_cli PRIVATE presentpostures)
target_link_libraries(presentpostures_cli PRIVATE presentpostures::presentpostures presentpostures_strict_warnings
                                                  CLI11::CLI11 nlohmann_json::nlohmann_json Threads::Threads
                                                  presentpostures::metrics)
if(TARGET presentpostures_osc)
  # KinectV2-OSC in, VMC out: the send-kinect and live commands (liblo).
  target_sources(presentpostures_cli PRIVATE presentpostures/cmd_live.cpp presentpostures/cmd_send_kinect.cpp)
  target_link_libraries(presentpostures_cli PRIVATE presentpostures_osc)
  target_compile_definitions(presentpostures_cli PRIVATE PRESENTPOSTURES_HAVE_OSC)
endif()
# Install component "cli", OPTIONAL: installing the headers and package config needs no build,
# so an unbuilt program is skipped (with a message), not an error.
install(TARGETS presentpostures_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT cli OPTIONAL)
install(CODE "if(NOT EXISTS \"$<TARGET_FILE:presentpostures_cli>\")
  message(STATUS \"presentpostures: the command-line program is not built, not installed\")
endif()" COMPONENT cli)

# The small programs that use the library itself (examples/*.cpp other than the CLI).
include(${CMAKE_CURRENT_SOURCE_DIR}/library_examples.cmake)
