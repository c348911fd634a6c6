# End-to-end tests that drive the real executables.
add_test(NAME e2e_cli COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli_e2e.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(e2e_cli PROPERTIES
  ENVIRONMENT "POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache" TIMEOUT 600)
