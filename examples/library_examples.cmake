# Small programs that use the library itself (README, "A short tour"): public API only.
# Each is run by ctest on bundled data (tests/examples/check_examples.sh checks the output).
foreach(example replay_table calibrate_watch resample_imu live_watch)
  add_executable(${example} ${example}.cpp)
  target_link_libraries(${example} PRIVATE presentpostures::presentpostures presentpostures_strict_warnings)
endforeach()
target_link_libraries(replay_table PRIVATE presentpostures::metrics nlohmann_json::nlohmann_json)
target_link_libraries(calibrate_watch PRIVATE nlohmann_json::nlohmann_json)
# A whole replay: under CI's sanitizers it gets the slow tests' flags (-O1), as test_replay does.
separate_arguments(replay_table_flags UNIX_COMMAND "${PRESENTPOSTURES_SLOW_TEST_FLAGS}")
target_compile_options(replay_table PRIVATE ${replay_table_flags})
if(PRESENTPOSTURES_BUILD_TESTS)
  foreach(example replay_table calibrate_watch resample_imu live_watch)
    add_test(NAME example_${example}
             COMMAND bash ${PROJECT_SOURCE_DIR}/tests/examples/check_examples.sh ${example}
                     $<TARGET_FILE:${example}> $<TARGET_FILE:presentpostures_cli>
             WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  endforeach()
endif()
