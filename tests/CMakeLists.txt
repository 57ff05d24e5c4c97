find_package(Catch2 2.13 REQUIRED)

# Catch2's main is compiled once and shared by every test program.
add_library(presentpostures_catch_main STATIC catch_main.cpp)
target_link_libraries(presentpostures_catch_main PUBLIC Catch2::Catch2)
target_compile_features(presentpostures_catch_main PUBLIC cxx_std_17)

# Real recordings the tests read (copied into the project, see data/README.md).
set(PRESENTPOSTURES_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)

# Extra compile options for the test programs marked SLOW (whole simulated sessions, many
# random solves). CI's sanitizer build passes -O1: at -O0 with ASan + UBSan test_replay ran
# 266 s, at -O1 30 s, for about 80 s more compile time (README, "Build time").
set(PRESENTPOSTURES_SLOW_TEST_FLAGS "" CACHE STRING "Compile options for the slow test programs")

# presentpostures_add_test(NAME source... [SLOW] [LIBS lib...] [SHARDS tag...]): one test
# program, one ctest entry; with SHARDS one entry per Catch tag (NAME_<tag>) and
# NAME_rest for every test case without one of them, so `ctest -j` runs a slow
# program's parts in parallel (under ASan + UBSan test_replay is the longest program) and no
# test case is left out. SLOW adds PRESENTPOSTURES_SLOW_TEST_FLAGS.
function(presentpostures_add_test name)
  cmake_parse_arguments(ARG "SLOW" "" "LIBS;SHARDS" ${ARGN})
  add_executable(${name} ${ARG_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE presentpostures::presentpostures presentpostures_catch_main
                                        presentpostures_strict_warnings ${ARG_LIBS})
  if(ARG_SLOW)
    separate_arguments(slow_flags UNIX_COMMAND "${PRESENTPOSTURES_SLOW_TEST_FLAGS}")
    target_compile_options(${name} PRIVATE ${slow_flags})
  endif()
  target_compile_definitions(${name} PRIVATE
    PRESENTPOSTURES_TEST_DATA_DIR="${PRESENTPOSTURES_TEST_DATA_DIR}")
  if(NOT ARG_SHARDS)
    add_test(NAME ${name} COMMAND ${name})
    return()
  endif()
  set(rest "")
  foreach(tag ${ARG_SHARDS})
    add_test(NAME ${name}_${tag} COMMAND ${name} "[${tag}]")
    string(APPEND rest "~[${tag}]")
  endforeach()
  add_test(NAME ${name}_rest COMMAND ${name} "${rest}")
endfunction()

presentpostures_add_test(test_quaternion test_quaternion.cpp)
presentpostures_add_test(test_calibration test_calibration.cpp)
presentpostures_add_test(test_auto_calibration test_auto_calibration.cpp SLOW)
presentpostures_add_test(test_csv test_csv.cpp)
presentpostures_add_test(test_skeleton test_skeleton.cpp)
presentpostures_add_test(test_kinect_v2 test_kinect_v2.cpp)
presentpostures_add_test(test_setups test_setups.cpp)
presentpostures_add_test(test_fusion test_fusion.cpp)
presentpostures_add_test(test_bvh test_bvh.cpp)
presentpostures_add_test(test_bvh_reader test_bvh_reader.cpp)
if(PRESENTPOSTURES_BUILD_EXAMPLES)
  # Runs the presentpostures program (kinect command) on real and broken files.
  presentpostures_add_test(test_cmd_kinect test_cmd_kinect.cpp)
  add_dependencies(test_cmd_kinect presentpostures_cli)
  target_compile_definitions(test_cmd_kinect PRIVATE PRESENTPOSTURES_CLI="$<TARGET_FILE:presentpostures_cli>")
endif()
presentpostures_add_test(test_resample test_resample.cpp)
presentpostures_add_test(test_clock test_clock.cpp)
presentpostures_add_test(test_smartwatch_udp test_smartwatch_udp.cpp)
find_package(Threads REQUIRED)
presentpostures_add_test(test_udp_receiver test_udp_receiver.cpp LIBS Threads::Threads)
if(PRESENTPOSTURES_BUILD_EXAMPLES)
  # send -> listen over loopback, clean stops, malformed input exits 2, receive -> replay (cli/send_listen.sh).
  foreach(mode roundtrip signals malformed replay)
    add_test(NAME cli_send_listen_${mode}
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/send_listen.sh $<TARGET_FILE:presentpostures_cli>
                     ${PRESENTPOSTURES_TEST_DATA_DIR}/android_rotvec_digit0.csv ${mode})
  endforeach()
endif()
if(PRESENTPOSTURES_BUILD_EXAMPLES)
  # `presentpostures resample` and `sync` on good and malformed inputs (exit codes, formats).
  add_test(NAME cli_resample_sync
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:presentpostures_cli>
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/cli_resample_sync
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_clock/check_resample_sync.cmake)
endif()
presentpostures_add_test(test_pattern test_pattern.cpp)
if(TARGET presentpostures::metrics)
  presentpostures_add_test(test_metrics test_metrics.cpp LIBS presentpostures::metrics)
  # A session simulated from the CMU BVH, replayed (the replay needs metrics.hpp).
  presentpostures_add_test(test_bvh_presenter test_bvh_presenter.cpp LIBS presentpostures::metrics)
  # Simulator and replay end to end (sim/, pipeline/: they also need nlohmann_json).
  find_package(nlohmann_json 3 REQUIRED)
  # Issue 22: validate.hpp, event fields, resampler spans, duplicates, receiver admission.
  presentpostures_add_test(test_input_validation test_input_validation.cpp
                           LIBS presentpostures::metrics nlohmann_json::nlohmann_json Threads::Threads)
  presentpostures_add_test(test_replay test_replay.cpp SLOW LIBS presentpostures::metrics nlohmann_json::nlohmann_json
                           SHARDS fusion auto_calibration setting2 table1)
endif()
if(PRESENTPOSTURES_BUILD_EXAMPLES)
  add_subdirectory(cli)
endif()

# Session log (XDF). libxdf is the independent reader the tests compare with.
# It copies XML chunks as C strings without a terminator (reads past its
# buffer), which ASan reports inside libxdf.so; that library's interceptor
# reports are suppressed, nothing else.
find_package(libxdf CONFIG REQUIRED)
add_executable(xdf_record_helper xdf_record_helper.cpp)
target_link_libraries(xdf_record_helper PRIVATE presentpostures::presentpostures presentpostures_strict_warnings)
presentpostures_add_test(test_xdf test_xdf.cpp LIBS XDF::xdf_shared)
presentpostures_add_test(test_session_log test_session_log.cpp LIBS XDF::xdf_shared)
add_dependencies(test_session_log xdf_record_helper)
target_compile_definitions(test_session_log PRIVATE
  PRESENTPOSTURES_XDF_RECORD_HELPER="$<TARGET_FILE:xdf_record_helper>")
if(PRESENTPOSTURES_BUILD_EXAMPLES)
  # The kill test also runs the real recorder, `presentpostures receive`.
  target_compile_definitions(test_session_log PRIVATE PRESENTPOSTURES_CLI_PROGRAM="$<TARGET_FILE:presentpostures_cli>")
  add_dependencies(test_session_log presentpostures_cli)
endif()
set_tests_properties(test_xdf test_session_log PROPERTIES ENVIRONMENT
  "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:suppressions=${CMAKE_CURRENT_SOURCE_DIR}/libxdf.asan-suppressions")

add_subdirectory(consumer)
if(PRESENTPOSTURES_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
