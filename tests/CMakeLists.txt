find_package(Catch2 2.13 REQUIRED)

# Catch2's main is compiled once and shared by every test program.
add_library(presentpostures_catch_main STATIC catch_main.cpp)
target_link_libraries(presentpostures_catch_main PUBLIC Catch2::Catch2)
target_compile_features(presentpostures_catch_main PUBLIC cxx_std_17)

# Real recordings the tests read (copied into the project, see data/README.md).
set(PRESENTPOSTURES_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)

# PRESENTPOSTURES_SLOW_TEST_FLAGS (top-level CMakeLists.txt): extra options for the programs marked
# SLOW. CI's sanitizer build passes -O1: at -O0 with ASan + UBSan test_replay ran 266 s, at -O1
# 30 s, for about 80 s more compile time (docs/build.md).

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
presentpostures_add_test(test_symmetric_eigen test_symmetric_eigen.cpp)
presentpostures_add_test(test_calibration test_calibration.cpp)
presentpostures_add_test(test_pose_limit test_pose_limit.cpp)
presentpostures_add_test(test_auto_calibration test_auto_calibration.cpp SLOW)
presentpostures_add_test(test_latency test_latency.cpp SLOW)
presentpostures_add_test(test_csv test_csv.cpp)
presentpostures_add_test(test_skeleton test_skeleton.cpp)
presentpostures_add_test(test_api test_api.cpp)
presentpostures_add_test(test_kinect_v2 test_kinect_v2.cpp)
presentpostures_add_test(test_setups test_setups.cpp)
presentpostures_add_test(test_fusion test_fusion.cpp)
presentpostures_add_test(test_bvh test_bvh.cpp)
presentpostures_add_test(test_bvh_reader test_bvh_reader.cpp)
if(TARGET presentpostures_cli)
  # Runs the presentpostures program (kinect command) on real and broken files.
  presentpostures_add_test(test_cmd_kinect test_cmd_kinect.cpp)
  add_dependencies(test_cmd_kinect presentpostures_cli)
  target_compile_definitions(test_cmd_kinect PRIVATE PRESENTPOSTURES_CLI="$<TARGET_FILE:presentpostures_cli>")
endif()
presentpostures_add_test(test_resample test_resample.cpp)
presentpostures_add_test(test_int128 test_int128.cpp)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang" AND NOT CMAKE_CROSSCOMPILING)
  # One ABI (docs/kernels.md): a -march=native translation unit linked with default-flag ones.
  presentpostures_add_test(test_abi_mixed_isa test_abi_mixed_isa.cpp abi/abi_native.cpp)
  set_source_files_properties(abi/abi_native.cpp PROPERTIES COMPILE_OPTIONS -march=native)
endif()
presentpostures_add_test(test_clock test_clock.cpp)
presentpostures_add_test(test_smartwatch_udp test_smartwatch_udp.cpp)
find_package(Threads REQUIRED)
presentpostures_add_test(test_udp_receiver test_udp_receiver.cpp LIBS Threads::Threads)
if(TARGET presentpostures_cli)
  # send -> listen over loopback, clean stops, malformed input exits 2, receive -> replay, the 1 Hz report
  # bounded with 300 sensors (cli/send_listen.sh).
  foreach(mode roundtrip signals malformed replay many_sensors)
    add_test(NAME cli_send_listen_${mode}
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/send_listen.sh $<TARGET_FILE:presentpostures_cli>
                     ${PRESENTPOSTURES_TEST_DATA_DIR}/android_rotvec_digit0.csv ${mode})
  endforeach()
endif()
find_program(PRESENTPOSTURES_OSCDUMP oscdump)  # liblo-tools: the independent OSC decoder
if(TARGET presentpostures_cli AND TARGET presentpostures_osc AND PRESENTPOSTURES_OSCDUMP)
  # send + send-kinect -> live --record --vmc -> oscdump, a watch silent for 5 s, then replay (cli/live_loopback.sh).
  add_test(NAME cli_live_loopback
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/live_loopback.sh $<TARGET_FILE:presentpostures_cli>
                   ${PRESENTPOSTURES_OSCDUMP} ${PROJECT_SOURCE_DIR}/examples/data/session_setting2.xdf)
  set_tests_properties(cli_live_loopback PROPERTIES TIMEOUT 600)
  # send + send-kinect of a simulated session -> live --board --ink: the ink files mid-run and at the
  # end, parsed by python3's xml.etree, against `replay --ink` of the recording (cli/live_ink.sh).
  find_program(PRESENTPOSTURES_PYTHON3 python3)
  add_test(NAME cli_live_ink COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/live_ink.sh
                                     $<TARGET_FILE:presentpostures_cli> ${PRESENTPOSTURES_PYTHON3})
  set_tests_properties(cli_live_ink PROPERTIES TIMEOUT 600)
endif()
if(TARGET presentpostures_cli)
  # `presentpostures resample` and `sync` on good and malformed inputs (exit codes, formats).
  add_test(NAME cli_resample_sync
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:presentpostures_cli>
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/cli_resample_sync
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_clock/check_resample_sync.cmake)
endif()
if(TARGET presentpostures_osc)
  # KinectV2-OSC in and VMC out (liblo); test_vmc decodes with liblo's oscdump (liblo-tools).
  presentpostures_add_test(test_kinect_osc test_kinect_osc.cpp LIBS presentpostures_osc)
  if(PRESENTPOSTURES_OSCDUMP)
    presentpostures_add_test(test_vmc test_vmc.cpp LIBS presentpostures_osc)
    target_compile_definitions(test_vmc PRIVATE PRESENTPOSTURES_OSCDUMP="${PRESENTPOSTURES_OSCDUMP}")
  else()
    message(STATUS "presentpostures: oscdump not found (Debian liblo-tools): test_vmc is not built")
  endif()
endif()
presentpostures_add_test(test_pattern test_pattern.cpp)
presentpostures_add_test(test_ink test_ink.cpp)
if(TARGET presentpostures::metrics)
  presentpostures_add_test(test_metrics test_metrics.cpp LIBS presentpostures::metrics)
  # The same tests through nanoflann's 1.5+ API (SearchParameters): by default nanoflann 1.10.0's
  # own header, kept under tests/nanoflann with its licence (README.md there); point
  # PRESENTPOSTURES_TEST_NANOFLANN_DIR at another directory holding a nanoflann.hpp to test that.
  set(PRESENTPOSTURES_TEST_NANOFLANN_DIR ${CMAKE_CURRENT_SOURCE_DIR}/nanoflann
      CACHE PATH "Directory of the nanoflann.hpp (1.5 or later) for test_metrics_nanoflann_1_5_api")
  if(NOT EXISTS ${PRESENTPOSTURES_TEST_NANOFLANN_DIR}/nanoflann.hpp)
    # A build directory configured before the header moved caches the old place.
    message(STATUS "PresentPostures: no nanoflann.hpp in ${PRESENTPOSTURES_TEST_NANOFLANN_DIR}; using tests/nanoflann")
    set(PRESENTPOSTURES_TEST_NANOFLANN_DIR ${CMAKE_CURRENT_SOURCE_DIR}/nanoflann CACHE PATH
        "Directory of the nanoflann.hpp (1.5 or later) for test_metrics_nanoflann_1_5_api" FORCE)
  endif()
  presentpostures_add_test(test_metrics_nanoflann_1_5_api test_metrics.cpp LIBS presentpostures::metrics)
  target_include_directories(test_metrics_nanoflann_1_5_api SYSTEM BEFORE PRIVATE ${PRESENTPOSTURES_TEST_NANOFLANN_DIR})
  target_compile_definitions(test_metrics_nanoflann_1_5_api PRIVATE PRESENTPOSTURES_TEST_NANOFLANN_1_5)
  # A session simulated from the CMU BVH, replayed (the replay needs metrics.hpp).
  presentpostures_add_test(test_bvh_presenter test_bvh_presenter.cpp LIBS presentpostures::metrics)
  # Simulator and replay end to end (sim/, pipeline/: they also need nlohmann_json).
  find_package(nlohmann_json 3 QUIET)
  if(nlohmann_json_FOUND)
    presentpostures_add_test(test_replay test_replay.cpp SLOW LIBS presentpostures::metrics nlohmann_json::nlohmann_json
                             SHARDS fusion auto_calibration setting2 table1)
    # Issue 22: validate.hpp, event fields, resampler spans, duplicates, receiver admission.
    presentpostures_add_test(test_input_validation test_input_validation.cpp
                             LIBS presentpostures::metrics nlohmann_json::nlohmann_json Threads::Threads)
    # Issue 20: latency, automatic calibration's checks, diagnostics (simulate and replay end to end).
    presentpostures_add_test(test_calibration_fusion test_calibration_fusion.cpp SLOW LIBS presentpostures::metrics
                             nlohmann_json::nlohmann_json)
    # The online pipeline: deadlines, presenter, calibration states, memory, loopback pacing.
    presentpostures_add_test(test_live test_live.cpp SLOW
                             LIBS presentpostures::metrics nlohmann_json::nlohmann_json Threads::Threads)
  else()
    message(WARNING "presentpostures: nlohmann-json (Debian nlohmann-json3-dev) not found: test_replay and test_live not built")
  endif()
endif()
if(TARGET presentpostures_cli)
  add_subdirectory(cli)
endif()

# Session log (XDF). libxdf is the independent reader the tests compare with.
# It copies XML chunks as C strings without a terminator (reads past its
# buffer), which ASan reports inside libxdf.so; that library's interceptor
# reports are suppressed, nothing else.
find_package(libxdf CONFIG QUIET)
if(NOT libxdf_FOUND)
  message(WARNING "presentpostures: libxdf (Debian libxdf-dev) not found: test_xdf and test_session_log not built")
else()
  add_executable(xdf_record_helper xdf_record_helper.cpp)
  target_link_libraries(xdf_record_helper PRIVATE presentpostures::presentpostures presentpostures_strict_warnings)
  presentpostures_add_test(test_xdf test_xdf.cpp LIBS XDF::xdf_shared)
  presentpostures_add_test(test_session_log test_session_log.cpp LIBS XDF::xdf_shared)
  add_dependencies(test_session_log xdf_record_helper)
  target_compile_definitions(test_session_log PRIVATE
    PRESENTPOSTURES_XDF_RECORD_HELPER="$<TARGET_FILE:xdf_record_helper>")
  if(TARGET presentpostures_cli)
    # The kill test also runs the real recorder, `presentpostures receive`.
    target_compile_definitions(test_session_log PRIVATE PRESENTPOSTURES_CLI_PROGRAM="$<TARGET_FILE:presentpostures_cli>")
    add_dependencies(test_session_log presentpostures_cli)
  endif()
  set_tests_properties(test_xdf test_session_log PROPERTIES ENVIRONMENT
    "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:suppressions=${CMAKE_CURRENT_SOURCE_DIR}/libxdf.asan-suppressions")
endif()

add_subdirectory(consumer)
if(PRESENTPOSTURES_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
# InkML and SVG ink writers (io/inkml.hpp needs pugixml, Debian libpugixml-dev).
find_package(pugixml QUIET)
if(TARGET pugixml::pugixml)
  presentpostures_add_test(test_ink_io test_ink_io.cpp LIBS pugixml::pugixml)
else()
  message(STATUS "pugixml not found (Debian libpugixml-dev): test_ink_io and replay --ink are off")
endif()
# The live viewer's HTTP + WebSocket server (adapters/ws_view.hpp: Debian libwebsocketpp-dev, libboost-dev).
find_path(PRESENTPOSTURES_WEBSOCKETPP_INCLUDE websocketpp/server.hpp)
find_package(Boost 1.66 QUIET)
if(PRESENTPOSTURES_WEBSOCKETPP_INCLUDE AND Boost_FOUND)
  presentpostures_add_test(test_ws_view test_ws_view.cpp LIBS Threads::Threads Boost::headers)
else()
  message(STATUS "websocketpp or Boost not found (Debian libwebsocketpp-dev libboost-dev): test_ws_view is off")
endif()
if(PRESENTPOSTURES_BUILD_EXAMPLES)
  # viewer.html in headless Chromium (tests/viewer/viewer_replay.mjs, docs/viewer.md). Needs node and
  # viewer/node_modules (bash scripts/install-viewer.sh); without them the test fails, it never skips.
  find_program(PRESENTPOSTURES_NODE node)
  if(PRESENTPOSTURES_NODE)
    add_test(NAME viewer_replay
             COMMAND ${PRESENTPOSTURES_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer_replay.mjs
                     $<TARGET_FILE:presentpostures_cli> ${CMAKE_CURRENT_BINARY_DIR}/viewer_replay)
  else()
    add_test(NAME viewer_replay COMMAND sh -c "echo 'viewer_replay: node not found' >&2; exit 1")
  endif()
  set_tests_properties(viewer_replay PROPERTIES TIMEOUT 900)
  # The live view: send + send-kinect into `live --view-port --ink`, the page in headless Chromium
  # following the stream (tests/viewer/viewer_live.mjs).
  if(PRESENTPOSTURES_NODE AND PRESENTPOSTURES_WEBSOCKETPP_INCLUDE AND Boost_FOUND AND TARGET presentpostures_osc)
    add_test(NAME viewer_live COMMAND ${PRESENTPOSTURES_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer_live.mjs
                                      $<TARGET_FILE:presentpostures_cli> ${CMAKE_CURRENT_BINARY_DIR}/viewer_live)
  else()
    add_test(NAME viewer_live
             COMMAND sh -c "echo 'viewer_live: node, websocketpp, Boost or liblo not found' >&2; exit 1")
  endif()
  set_tests_properties(viewer_live PROPERTIES TIMEOUT 600)
endif()
