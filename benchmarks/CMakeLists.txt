find_package(benchmark REQUIRED)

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
  find_package(nlohmann_json 3 REQUIRED)
  presentpostures_add_benchmark(bench_replay bench_replay.cpp LIBS presentpostures::metrics nlohmann_json::nlohmann_json)
  presentpostures_add_benchmark(bench_live bench_live.cpp LIBS presentpostures::metrics nlohmann_json::nlohmann_json)
endif()
if(TARGET presentpostures_osc)
  # End-to-end loopback latency of the live data path (watch UDP + KinectV2-OSC in, VMC out).
  find_package(nlohmann_json 3 REQUIRED)
  presentpostures_add_benchmark(bench_live_io bench_live_io.cpp LIBS presentpostures_osc nlohmann_json::nlohmann_json
                                Threads::Threads)
  target_compile_definitions(bench_live_io PRIVATE PRESENTPOSTURES_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
endif()
