find_package(benchmark QUIET)
if(NOT benchmark_FOUND)
  message(WARNING "presentpostures: Google Benchmark (Debian libbenchmark-dev) not found: benchmarks not built")
  return()
endif()

# presentpostures_add_benchmark(NAME source... [LIBS lib...])
function(presentpostures_add_benchmark name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  add_executable(${name} ${ARG_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE presentpostures::presentpostures presentpostures_strict_warnings
                                        benchmark::benchmark ${ARG_LIBS})
endfunction()

presentpostures_add_benchmark(bench_calibration bench_calibration.cpp)
find_package(Threads REQUIRED)
presentpostures_add_benchmark(bench_smartwatch_udp bench_smartwatch_udp.cpp LIBS Threads::Threads)
presentpostures_add_benchmark(bench_xdf bench_xdf.cpp)
presentpostures_add_benchmark(bench_resample bench_resample.cpp)
if(TARGET presentpostures::metrics)
  presentpostures_add_benchmark(bench_metrics bench_metrics.cpp LIBS presentpostures::metrics)
  find_package(nlohmann_json 3 QUIET)
  if(nlohmann_json_FOUND)
    presentpostures_add_benchmark(bench_replay bench_replay.cpp LIBS presentpostures::metrics nlohmann_json::nlohmann_json)
    presentpostures_add_benchmark(bench_live bench_live.cpp LIBS presentpostures::metrics nlohmann_json::nlohmann_json)
    # tests/kinect_body_support.hpp: the synthetic body test_live.cpp uses too.
    target_include_directories(bench_live PRIVATE ${PROJECT_SOURCE_DIR}/tests)
    # The replay command as a whole (runs the presentpostures program as a child process).
    if(TARGET presentpostures_cli)
      presentpostures_add_benchmark(bench_replay_command bench_replay_command.cpp
                                    LIBS presentpostures::metrics nlohmann_json::nlohmann_json)
      target_compile_definitions(bench_replay_command PRIVATE PRESENTPOSTURES_CLI="$<TARGET_FILE:presentpostures_cli>")
      add_dependencies(bench_replay_command presentpostures_cli)
    endif()
  endif()
endif()
if(TARGET presentpostures_osc AND TARGET nlohmann_json::nlohmann_json)
  # End-to-end loopback latency of the live data path (watch UDP + KinectV2-OSC in, VMC out).
  presentpostures_add_benchmark(bench_live_io bench_live_io.cpp LIBS presentpostures_osc nlohmann_json::nlohmann_json
                                Threads::Threads)
  target_compile_definitions(bench_live_io PRIVATE PRESENTPOSTURES_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
endif()
