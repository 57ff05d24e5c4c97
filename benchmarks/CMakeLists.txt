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
  # The replay command as a whole (runs the presentpostures program as a child process).
  if(TARGET presentpostures_cli)
    presentpostures_add_benchmark(bench_replay_command bench_replay_command.cpp
                                  LIBS presentpostures::metrics nlohmann_json::nlohmann_json)
    target_compile_definitions(bench_replay_command PRIVATE PRESENTPOSTURES_CLI="$<TARGET_FILE:presentpostures_cli>")
    add_dependencies(bench_replay_command presentpostures_cli)
  endif()
endif()
