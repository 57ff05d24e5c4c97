# A user's project consuming the package, installed (find_package) and vendored (add_subdirectory).
foreach(mode IN ITEMS find_package add_subdirectory)
  add_test(NAME consumer_${mode}
           COMMAND ${CMAKE_COMMAND} -DMODE=${mode} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                   -DBUILD_DIR=${PROJECT_BINARY_DIR} -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/${mode}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/run_consumer.cmake)
endforeach()
