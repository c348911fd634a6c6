find_package(GTest REQUIRED)
include(GoogleTest)

# Shared helpers: mesh validity checks (every mesh a test makes goes through them).
add_library(cambium_test_support STATIC support/mesh_check.cpp)
target_include_directories(cambium_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(cambium_test_support PUBLIC cambium_core GTest::gtest)

# cambium_test(NAME SOURCES ... LIBS ...)
function(cambium_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} cambium_test_support GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}" CAMBIUM_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache")
endfunction()

foreach(layer lsystem species spec skeleton foliage model compute flow bark material mesh volume encode preview engine cache batch http overload faults scaleout soak deploy client e2e fuzz)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/CMakeLists.txt)
    add_subdirectory(${layer})
  endif()
endforeach()
# The web viewer (client/web) in a real browser, and its JSON pointer locator.
add_subdirectory(web)

if(CAMBIUM_BUILD_BENCH AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()

# The hostile HTTP suite: a real cambiumd under attack (beside the layer list, so that
# it merges with other layers' additions).
add_subdirectory(hostile)
