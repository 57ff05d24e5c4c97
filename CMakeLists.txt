cmake_minimum_required(VERSION 3.20)

# The version lives in include/presentpostures/version.hpp only.
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/include/presentpostures/version.hpp" _pp_version_lines
     REGEX "#define PRESENTPOSTURES_VERSION_(MAJOR|MINOR|PATCH) ")
foreach(_line IN LISTS _pp_version_lines)
  if(_line MATCHES "#define PRESENTPOSTURES_VERSION_(MAJOR|MINOR|PATCH) ([0-9]+)")
    set(_pp_${CMAKE_MATCH_1} ${CMAKE_MATCH_2})
  endif()
endforeach()

project(presentpostures VERSION ${_pp_MAJOR}.${_pp_MINOR}.${_pp_PATCH}
        DESCRIPTION "Header-only fusion of Kinect v2 skeletons and smartwatch IMU orientations"
        LANGUAGES CXX)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(PRESENTPOSTURES_IS_TOP_LEVEL ON)
else()
  set(PRESENTPOSTURES_IS_TOP_LEVEL OFF)
endif()

option(PRESENTPOSTURES_BUILD_TESTS "Build the tests" ${PRESENTPOSTURES_IS_TOP_LEVEL})
option(PRESENTPOSTURES_BUILD_EXAMPLES "Build the presentpostures command-line program" ${PRESENTPOSTURES_IS_TOP_LEVEL})
option(PRESENTPOSTURES_BUILD_BENCHMARKS "Build the benchmarks" ${PRESENTPOSTURES_IS_TOP_LEVEL})
option(PRESENTPOSTURES_NATIVE "Build our own targets with -march=native (faster SIMD paths, not portable)" OFF)
option(PRESENTPOSTURES_BUILD_FUZZERS "Build the libFuzzer targets in tests/fuzz (clang)" OFF)
option(PRESENTPOSTURES_WERROR "Treat warnings as errors on our own targets" OFF)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

add_library(presentpostures INTERFACE)
add_library(presentpostures::presentpostures ALIAS presentpostures)
target_include_directories(presentpostures INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(presentpostures INTERFACE cxx_std_17)
target_link_libraries(presentpostures INTERFACE Eigen3::Eigen)

# presentpostures::metrics: the core plus nanoflann, for metrics.hpp only.
# Optional: without nanoflann the core target is unchanged and the metrics
# target (and everything built on it) is simply absent.
find_package(nanoflann QUIET)
if(TARGET nanoflann::nanoflann)
  # Global, so a parent project that add_subdirectory()s us can link the target too.
  set_target_properties(nanoflann::nanoflann PROPERTIES IMPORTED_GLOBAL TRUE)
  add_library(presentpostures_metrics INTERFACE)
  add_library(presentpostures::metrics ALIAS presentpostures_metrics)
  set_target_properties(presentpostures_metrics PROPERTIES EXPORT_NAME metrics)
  target_link_libraries(presentpostures_metrics INTERFACE presentpostures nanoflann::nanoflann)
else()
  message(STATUS "presentpostures: nanoflann not found, presentpostures::metrics (metrics.hpp) not available")
endif()

# presentpostures_osc: the core plus liblo, for adapters/kinect_osc.hpp and adapters/vmc.hpp
# (KinectV2-OSC in, VMC out). Optional: without liblo (Debian liblo-dev, pkg-config `liblo`)
# the core target is unchanged and the OSC adapters' tests and commands are not built.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(LIBLO QUIET IMPORTED_TARGET GLOBAL liblo)
endif()
if(TARGET PkgConfig::LIBLO)
  add_library(presentpostures_osc INTERFACE)
  target_link_libraries(presentpostures_osc INTERFACE presentpostures PkgConfig::LIBLO)
else()
  message(STATUS "presentpostures: liblo not found (Debian liblo-dev): the OSC adapters' tests and the "
                 "send-kinect and live commands are not built")
endif()

# Strict warnings for the project's own targets only; consumers never get them.
add_library(presentpostures_strict_warnings INTERFACE)
target_compile_options(presentpostures_strict_warnings INTERFACE
  $<$<CXX_COMPILER_ID:GNU,Clang,AppleClang>:-Wall -Wextra -Wpedantic -Wconversion -Wshadow>
  $<$<AND:$<CXX_COMPILER_ID:GNU,Clang,AppleClang>,$<BOOL:${PRESENTPOSTURES_WERROR}>>:-Werror>
  $<$<AND:$<CXX_COMPILER_ID:GNU,Clang,AppleClang>,$<BOOL:${PRESENTPOSTURES_NATIVE}>>:-march=native>)

# Installation: headers, CMake package (config + version), pkg-config file.
install(DIRECTORY include/presentpostures DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS presentpostures EXPORT presentposturesTargets)
set(PRESENTPOSTURES_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/presentpostures)
install(EXPORT presentposturesTargets NAMESPACE presentpostures:: DESTINATION ${PRESENTPOSTURES_CMAKE_DIR})
if(TARGET presentpostures_metrics)
  # Its own export set, loaded by the package config only when nanoflann is found there.
  install(TARGETS presentpostures_metrics EXPORT presentposturesMetricsTargets)
  install(EXPORT presentposturesMetricsTargets NAMESPACE presentpostures:: DESTINATION ${PRESENTPOSTURES_CMAKE_DIR})
endif()
configure_package_config_file(cmake/presentposturesConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/presentposturesConfig.cmake
  INSTALL_DESTINATION ${PRESENTPOSTURES_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/presentposturesConfigVersion.cmake
  COMPATIBILITY SameMajorVersion ARCH_INDEPENDENT)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/presentposturesConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/presentposturesConfigVersion.cmake
        DESTINATION ${PRESENTPOSTURES_CMAKE_DIR})
configure_file(cmake/presentpostures.pc.in ${CMAKE_CURRENT_BINARY_DIR}/presentpostures.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/presentpostures.pc DESTINATION ${CMAKE_INSTALL_DATADIR}/pkgconfig)

if(PRESENTPOSTURES_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(PRESENTPOSTURES_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(PRESENTPOSTURES_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
