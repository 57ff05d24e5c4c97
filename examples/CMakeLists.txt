find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
if(NOT TARGET presentpostures::metrics)
  message(FATAL_ERROR "the presentpostures program needs nanoflann (Debian libnanoflann-dev) for its metrics command")
endif()

# The presentpostures command-line program: main.cpp plus one file per subcommand.
add_executable(presentpostures_cli
  presentpostures/main.cpp
  presentpostures/cmd_info.cpp
  presentpostures/cmd_kinect.cpp
  presentpostures/cmd_listen.cpp
  presentpostures/cmd_calibrate.cpp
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
install(TARGETS presentpostures_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The small programs that use the library itself (examples/*.cpp other than the CLI).
include(${CMAKE_CURRENT_SOURCE_DIR}/library_examples.cmake)
