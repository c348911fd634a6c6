# The benchmark is its own target, not a test. Only this target uses -march=native and
# OpenMP: its native loop is the peer the kernel is measured against.
find_package(OpenMP REQUIRED)
add_executable(bench_core bench_core.cpp)
target_link_libraries(bench_core PRIVATE cambium_engine OpenMP::OpenMP_CXX)
target_compile_options(bench_core PRIVATE -O3 -march=native -fno-math-errno)
target_compile_definitions(bench_core PRIVATE
  CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}" CAMBIUM_BINARY_DIR="${PROJECT_BINARY_DIR}")

# L-system expansion + turtle speed (issue 6): no OpenCL, no peer.
add_executable(bench_lsystem bench_lsystem.cpp)
target_link_libraries(bench_lsystem PRIVATE cambium_spec cambium_species)
target_compile_definitions(bench_lsystem PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
