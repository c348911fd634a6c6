cmake_minimum_required(VERSION 3.25)
project(cambium VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(CAMBIUM_BUILD_TESTS "Build the test suite" ON)
option(CAMBIUM_BUILD_BENCH "Build the benchmark (tests/bench)" ON)
# A separate clang build of the parsing layers and the libFuzzer targets only
# (tests/fuzz; docs/security.md): configure with -DCMAKE_CXX_COMPILER=clang++
# -DCMAKE_C_COMPILER=clang -DCAMBIUM_FUZZ=ON in a build dir of its own.
option(CAMBIUM_FUZZ "Build only the libFuzzer targets with ASan + UBSan (clang)" OFF)

if(CAMBIUM_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "CAMBIUM_FUZZ=ON needs clang (-DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang)")
  endif()
  find_package(Threads REQUIRED)
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
  find_package(nlohmann_json 3.11 CONFIG REQUIRED)
  find_package(OpenSSL 3 REQUIRED)
  # Optimized a little, line tables only: the sub-build is part of CI (tests/fuzz/smoke.sh).
  set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O1 -gline-tables-only")
  set(CMAKE_C_FLAGS_RELWITHDEBINFO "-O1 -gline-tables-only")
  add_compile_options(-Wall -Wextra -Wno-unused-parameter -fno-omit-frame-pointer -UNDEBUG
                      -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined)
  set(CAMBIUM_FUZZ_LINK -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
  set(CAMBIUM_LAYERS lsystem species spec skeleton)
  add_subdirectory(server)
  add_subdirectory(tests/fuzz)
  return()
endif()

find_package(Threads REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter)
find_package(OpenCL 3.0 REQUIRED)
list(APPEND CMAKE_MODULE_PATH /usr/lib/x86_64-linux-gnu/cmake/OpenVDB)
find_package(OpenVDB 10 REQUIRED)
find_package(TBB REQUIRED)
find_package(draco 1.5 CONFIG REQUIRED)
find_package(meshoptimizer CONFIG REQUIRED)
find_package(Eigen3 3.3 CONFIG REQUIRED)
find_package(nlohmann_json 3.11 CONFIG REQUIRED)
find_package(OpenSSL 3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)

add_subdirectory(kernels)
add_subdirectory(server)
add_subdirectory(client)

if(CAMBIUM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
