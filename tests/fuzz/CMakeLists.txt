# libFuzzer targets (clang only): configure with -DCMAKE_CXX_COMPILER=clang++
# -DPRESENTPOSTURES_BUILD_FUZZERS=ON. Each target NAME has a seed corpus in corpus/NAME/.
# .ci/run builds them and runs each for a bounded time.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "PRESENTPOSTURES_BUILD_FUZZERS needs clang (libFuzzer)")
endif()

function(presentpostures_add_fuzzer name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE presentpostures::presentpostures presentpostures_strict_warnings)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
endfunction()
presentpostures_add_fuzzer(fuzz_xdf_reader fuzz_xdf_reader.cpp)
presentpostures_add_fuzzer(fuzz_smartwatch_packet fuzz_smartwatch_packet.cpp)
if(TARGET presentpostures_osc)
presentpostures_add_fuzzer(fuzz_kinect_osc fuzz_kinect_osc.cpp)
  target_link_libraries(fuzz_kinect_osc PRIVATE presentpostures_osc)
else()
  message(FATAL_ERROR "fuzz_kinect_osc needs liblo (Debian liblo-dev)")
endif()
presentpostures_add_fuzzer(fuzz_kinect_files fuzz_kinect_files.cpp)
presentpostures_add_fuzzer(fuzz_bvh_reader fuzz_bvh_reader.cpp)
# Structure-aware: generates sessions whose samples and event JSON carry hostile values.
find_package(nlohmann_json 3 REQUIRED)
presentpostures_add_fuzzer(fuzz_session_events fuzz_session_events.cpp)
target_link_libraries(fuzz_session_events PRIVATE presentpostures::metrics nlohmann_json::nlohmann_json)
