# A user's project consuming the package: installed (find_package with and without the metrics
# component, pkg-config), vendored (add_subdirectory), and installed from a configure with no
# optional dependency and no build (minimal). See run_consumer.cmake.
find_program(PRESENTPOSTURES_PKG_CONFIG pkg-config)
set(modes find_package find_package_core add_subdirectory minimal)
if(PRESENTPOSTURES_PKG_CONFIG)
  list(APPEND modes pkg-config)
else()
  message(WARNING "presentpostures: pkg-config not found: consumer_pkg-config not run")
endif()
foreach(mode IN LISTS modes)
  add_test(NAME consumer_${mode}
           COMMAND ${CMAKE_COMMAND} -DMODE=${mode} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                   -DBUILD_DIR=${PROJECT_BINARY_DIR} -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/${mode}
                   -DCXX=${CMAKE_CXX_COMPILER} -P ${CMAKE_CURRENT_SOURCE_DIR}/run_consumer.cmake)
endforeach()
