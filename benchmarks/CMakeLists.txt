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
endif()
