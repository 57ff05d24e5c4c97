# Command-line tests: each runs the presentpostures program once through check_cli.cmake.
set(cli $<TARGET_FILE:presentpostures_cli>)
set(data ${CMAKE_CURRENT_SOURCE_DIR}/data)
set(json_keys "shape_fit|shape_coverage|unit|std_kind")

# presentpostures_add_cli_test(NAME ARGS "a|b|..." [check_cli.cmake -D settings...])
function(presentpostures_add_cli_test name args)
  set(defines)
  foreach(setting IN LISTS ARGN)
    list(APPEND defines "-D${setting}")
  endforeach()
  add_test(NAME ${name} COMMAND ${CMAKE_COMMAND} "-DCOMMAND=${cli}|${args}" ${defines}
                                -P ${CMAKE_CURRENT_SOURCE_DIR}/check_cli.cmake)
endfunction()

# metrics: known distances (2-D: fit {0.1, 0.3, 0.5} with a tie, coverage {0.1, 0.3}; 3-D: fit 0.25).
presentpostures_add_cli_test(cli_metrics_2d "metrics|${data}/trace_2d.csv|--truth|${data}/truth_2d.csv"
  "JSON_KEYS=${json_keys}"
  "JSON_RANGES=shape_fit.mean:0.2999999999:0.3000000001|shape_fit.std:0.1632993161:0.1632993162|shape_fit.median:0.2999999999:0.3000000001|shape_fit.p95:0.4799999999:0.4800000001|shape_fit.max:0.4999999999:0.5000000001|shape_coverage.mean:0.1999999999:0.2000000001|shape_coverage.std:0.0999999999:0.1000000001|shape_coverage.p95:0.2899999999:0.2900000001|shape_coverage.max:0.2999999999:0.3000000001"
  "EXPECT_STDOUT=\"unit\": \"m\".*\"std_kind\": \"population\"")
presentpostures_add_cli_test(cli_metrics_3d "metrics|${data}/trace_3d.csv|--truth|${data}/truth_3d.csv"
  "JSON_KEYS=${json_keys}"
  "JSON_RANGES=shape_fit.mean:0.2499999999:0.2500000001|shape_fit.std:0:0|shape_coverage.mean:0.6403882031:0.6403882033|shape_coverage.max:1.0307764064:1.0307764065")

# metrics: malformed input exits 2 naming the file, the line (and column) and the problem.
presentpostures_add_cli_test(cli_metrics_bad_number "metrics|${data}/bad_number.csv|--truth|${data}/truth_2d.csv"
  EXPECT_RC=2 "EXPECT_STDERR=bad_number.csv:3:2: not a number: 'abc'" "EXPECT_STDOUT=^$")
presentpostures_add_cli_test(cli_metrics_nan "metrics|${data}/trace_2d.csv|--truth|${data}/nan.csv"
  EXPECT_RC=2 "EXPECT_STDERR=nan.csv:2:2: not a finite number")
presentpostures_add_cli_test(cli_metrics_empty "metrics|${data}/header_only.csv|--truth|${data}/truth_2d.csv"
  EXPECT_RC=2 "EXPECT_STDERR=header_only.csv:2: no points")
presentpostures_add_cli_test(cli_metrics_empty_truth "metrics|${data}/trace_2d.csv|--truth|${data}/header_only.csv"
  EXPECT_RC=2 "EXPECT_STDERR=header_only.csv:2: no points")
presentpostures_add_cli_test(cli_metrics_bad_header "metrics|${data}/bad_header.csv|--truth|${data}/truth_2d.csv"
  EXPECT_RC=2 "EXPECT_STDERR=bad_header.csv:1: expected header 'x,y' or 'x,y,z'")
presentpostures_add_cli_test(cli_metrics_bad_columns "metrics|${data}/bad_columns.csv|--truth|${data}/truth_2d.csv"
  EXPECT_RC=2 "EXPECT_STDERR=bad_columns.csv:3: expected 2 columns, got 3")
presentpostures_add_cli_test(cli_metrics_dimensions "metrics|${data}/trace_2d.csv|--truth|${data}/truth_3d.csv"
  EXPECT_RC=2 "EXPECT_STDERR=truth_3d.csv:1: truth has 3-D points but trace .*trace_2d.csv has 2-D points")
presentpostures_add_cli_test(cli_metrics_missing_file "metrics|${data}/no_such_file.csv|--truth|${data}/truth_2d.csv"
  EXPECT_RC=2 "EXPECT_STDERR=no_such_file.csv: cannot open file")

# pattern: header plus the documented number of points; written files feed metrics.
presentpostures_add_cli_test(cli_pattern_rectangle "pattern|--shape|rectangle|--size-m|0.5"
  EXPECT_LINES=2001 "EXPECT_STDOUT=^x,y\n-0.25,-0.25\n-0.249,-0.25\n")
presentpostures_add_cli_test(cli_pattern_circle "pattern|--shape|circle|--size-m|0.1|--spacing-mm|2"
  EXPECT_LINES=159 "EXPECT_STDOUT=^x,y\n0.05,0\n")
presentpostures_add_cli_test(cli_pattern_bad_shape "pattern|--shape|triangle|--size-m|0.5" EXPECT_RC=2
  "EXPECT_STDERR=triangle")
presentpostures_add_cli_test(cli_pattern_bad_size "pattern|--shape|circle|--size-m|-1" EXPECT_RC=2)
presentpostures_add_cli_test(cli_pattern_too_many "pattern|--shape|circle|--size-m|1e9" EXPECT_RC=2
  "EXPECT_STDERR=more than")
presentpostures_add_cli_test(cli_pattern_write "pattern|--shape|circle|--size-m|0.5|-o|${CMAKE_CURRENT_BINARY_DIR}/circle.csv"
  "EXPECT_STDOUT=^$")
set_tests_properties(cli_pattern_write PROPERTIES FIXTURES_SETUP cli_circle)
presentpostures_add_cli_test(cli_metrics_pattern_self
  "metrics|${CMAKE_CURRENT_BINARY_DIR}/circle.csv|--truth|${CMAKE_CURRENT_BINARY_DIR}/circle.csv"
  "JSON_KEYS=${json_keys}" "JSON_RANGES=shape_fit.max:0:0|shape_coverage.max:0:0")
set_tests_properties(cli_metrics_pattern_self PROPERTIES FIXTURES_REQUIRED cli_circle)

# simulate and replay: the bundled session's Table I, and bad input exits 2 with the reason.
set(bundled ${PROJECT_SOURCE_DIR}/examples/data/session_setting2.xdf)
presentpostures_add_cli_test(cli_replay_bundled "replay|${bundled}|--out|${CMAKE_CURRENT_BINARY_DIR}/replay_bundled"
  "EXPECT_STDOUT=Table I.*K +rectangle.*KW +circle.*KWA +rectangle.*fused +circle")
presentpostures_add_cli_test(cli_replay_not_xdf "replay|${data}/trace_2d.csv|--out|${CMAKE_CURRENT_BINARY_DIR}/replay_bad"
  EXPECT_RC=2 "EXPECT_STDERR=trace_2d.csv \\(byte 0\\): not an XDF file" "EXPECT_STDOUT=^$")
presentpostures_add_cli_test(cli_replay_bad_setup "replay|${bundled}|--setup|KX|--out|${CMAKE_CURRENT_BINARY_DIR}/replay_bad"
  EXPECT_RC=2 "EXPECT_STDERR=--setup")
presentpostures_add_cli_test(cli_replay_auto_calibration
  "replay|${bundled}|--setup|KWA|--calibration|auto|--out|${CMAKE_CURRENT_BINARY_DIR}/replay_auto"
  "EXPECT_STDOUT=Table I.*KWA +rectangle.*KWA +circle")
presentpostures_add_cli_test(cli_replay_bad_calibration
  "replay|${bundled}|--calibration|guess|--out|${CMAKE_CURRENT_BINARY_DIR}/replay_bad"
  EXPECT_RC=2 "EXPECT_STDERR=--calibration")
presentpostures_add_cli_test(cli_simulate_bad_setting "simulate|--seed|1|--setting|3|-o|x.xdf|--truth|x.csv"
  EXPECT_RC=2 "EXPECT_STDERR=--setting")
presentpostures_add_cli_test(cli_simulate_short "simulate|--seed|3|--duration-s|5|-o|${CMAKE_CURRENT_BINARY_DIR}/short.xdf|--truth|${CMAKE_CURRENT_BINARY_DIR}/short.csv")

# Issue 20: a presenter whose default pose sways 8 degrees: the bone offsets are refused and said
# so on stderr (sensor, step, spread, limit); --strict exits 1 because K W has no trace; a raised
# --max-pose-spread-deg calibrates and exits 0.
presentpostures_add_cli_test(cli_simulate_wobbly
  "simulate|--seed|48|--duration-s|25|--pose-sway-deg|8|-o|${CMAKE_CURRENT_BINARY_DIR}/wobbly.xdf|--truth|${CMAKE_CURRENT_BINARY_DIR}/wobbly.csv")
set_tests_properties(cli_simulate_wobbly PROPERTIES FIXTURES_SETUP cli_wobbly)
presentpostures_add_cli_test(cli_replay_strict
  "replay|${CMAKE_CURRENT_BINARY_DIR}/wobbly.xdf|--setup|KW|--strict|--out|${CMAKE_CURRENT_BINARY_DIR}/wobbly_replay"
  EXPECT_RC=1 "EXPECT_STDERR=refused: 192.168.0.105-0 bone_offset: .*limit 10.*setup KW has no trace")
presentpostures_add_cli_test(cli_replay_strict_lenient
  "replay|${CMAKE_CURRENT_BINARY_DIR}/wobbly.xdf|--setup|KW|--strict|--max-pose-spread-deg|30|--out|${CMAKE_CURRENT_BINARY_DIR}/wobbly_lenient"
  "EXPECT_STDOUT=Table I.*KW +rectangle")
set_tests_properties(cli_replay_strict cli_replay_strict_lenient PROPERTIES FIXTURES_REQUIRED cli_wobbly)

# A session simulated from the CMU chalkboard BVH (no board pattern): replay --truth writes the
# trace errors and traces.svg (the README's docs/cmu_chalkboard_traces.svg comes from these commands).
set(cmu ${PROJECT_SOURCE_DIR}/tests/data/cmu_79_32_chalkboard_writing.bvh)
presentpostures_add_cli_test(cli_simulate_cmu
  "simulate|--seed|7|--motion|${cmu}|-o|${CMAKE_CURRENT_BINARY_DIR}/cmu.xdf|--truth|${CMAKE_CURRENT_BINARY_DIR}/cmu_truth.csv")
set_tests_properties(cli_simulate_cmu PROPERTIES FIXTURES_SETUP cli_cmu)
presentpostures_add_cli_test(cli_replay_cmu_truth
  "replay|${CMAKE_CURRENT_BINARY_DIR}/cmu.xdf|--truth|${CMAKE_CURRENT_BINARY_DIR}/cmu_truth.csv|--out|${CMAKE_CURRENT_BINARY_DIR}/cmu_replay"
  "EXPECT_STDOUT=wrist trace against.*KW +writing +[0-9]+ .*KWA +writing"
  "EXPECT_FILE=${CMAKE_CURRENT_BINARY_DIR}/cmu_replay/traces.svg"
  "EXPECT_FILE_CONTENT=<svg .*truth \\(writing frames\\).*setup KW<.*<polyline")
set_tests_properties(cli_replay_cmu_truth PROPERTIES FIXTURES_REQUIRED cli_cmu)

if(TARGET presentpostures_osc)
  # send-kinect and live: malformed options and input exit 2 naming the problem.
  presentpostures_add_cli_test(cli_send_kinect_bad_to
    "send-kinect|${PRESENTPOSTURES_TEST_DATA_DIR}/laban_kinect_drawlines.csv|--format|laban|--to|localhost"
    EXPECT_RC=2 "EXPECT_STDERR=--to: expected IPv4ADDR:PORT, got 'localhost'")
  presentpostures_add_cli_test(cli_send_kinect_bad_format
    "send-kinect|${PRESENTPOSTURES_TEST_DATA_DIR}/laban_kinect_drawlines.csv|--format|csv|--to|127.0.0.1:9"
    EXPECT_RC=2 "EXPECT_STDERR=--format")
  presentpostures_add_cli_test(cli_send_kinect_bad_file
    "send-kinect|${data}/bad_number.csv|--format|laban|--to|127.0.0.1:9"
    EXPECT_RC=2 "EXPECT_STDERR=bad_number.csv:1")
  presentpostures_add_cli_test(cli_live_bad_setup "live|--setup|KWAX|--watch-port|0|--kinect-port|0"
    EXPECT_RC=2 "EXPECT_STDERR=--setup: expected K, KW, KWA or fused, got 'KWAX'")
  presentpostures_add_cli_test(cli_live_kinect_latency_auto
    "live|--kinect-latency|auto|--watch-port|0|--kinect-port|0"
    EXPECT_RC=2 "EXPECT_STDERR=--kinect-latency: 'off' or milliseconds in .*live cannot estimate it")
  presentpostures_add_cli_test(cli_live_bad_vmc "live|--vmc|nowhere|--watch-port|0|--kinect-port|0"
    EXPECT_RC=2 "EXPECT_STDERR=--vmc: expected IPv4ADDR:PORT, got 'nowhere'")
  presentpostures_add_cli_test(cli_live_ink_no_board
    "live|--ink|--out|${CMAKE_CURRENT_BINARY_DIR}/live_ink_bad|--watch-port|0|--kinect-port|0"
    EXPECT_RC=2 "EXPECT_STDERR=--ink needs --out DIR and --board SESSION.xdf")
  presentpostures_add_cli_test(cli_live_board_not_xdf "live|--board|${data}/trace_2d.csv|--watch-port|0|--kinect-port|0"
    EXPECT_RC=2 "EXPECT_STDERR=trace_2d.csv \\(byte 0\\): not an XDF file")
endif()
# Issue 22: hostile and careless input (tests/cli/hostile.sh; the files are tests/data/adversarial/).
find_package(nlohmann_json 3 REQUIRED)
add_executable(session_mutate_helper ${CMAKE_CURRENT_SOURCE_DIR}/../session_mutate_helper.cpp)
target_link_libraries(session_mutate_helper PRIVATE presentpostures::presentpostures presentpostures_strict_warnings
                                                    nlohmann_json::nlohmann_json)
foreach(group files options outputs sessions)
  add_test(NAME cli_hostile_${group}
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/hostile.sh ${cli} ${PRESENTPOSTURES_TEST_DATA_DIR} ${bundled}
                   $<TARGET_FILE:session_mutate_helper> ${group})
endforeach()
