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

# Profiling aid (not a test): the kernel's time per model and per opcode.
add_executable(kernel_probe kernel_probe.cpp)
target_link_libraries(kernel_probe PRIVATE cambium_engine)

# Particle flow (issue 7): particle-steps per second and total flow time on the
# 1,000-internode gen_tree.py tree.
add_executable(bench_flow bench_flow.cpp)
target_link_libraries(bench_flow PRIVATE cambium_flow cambium_spec cambium_skeleton)
target_include_directories(bench_flow PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(bench_flow PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# VDB level set against the mesh for the same request (issue 9).
add_executable(bench_volume bench_volume.cpp)
target_link_libraries(bench_volume PRIVATE cambium_engine)
target_compile_definitions(bench_volume PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Ray-marched preview (issue 9): 512 x 512 of the 1,000-internode gen_tree.py tree.
add_executable(bench_preview bench_preview.cpp)
target_link_libraries(bench_preview PRIVATE cambium_preview_trace cambium_spec cambium_skeleton)
target_compile_definitions(bench_preview PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Geometric bark (issue 8): flow time and bark time (spotted and ribbon) on the
# 1,000-internode gen_tree.py tree; --obj writes the bark as OBJ with vertex colours.
add_executable(bench_bark bench_bark.cpp)
target_link_libraries(bench_bark PRIVATE cambium_bark cambium_spec cambium_skeleton)
target_compile_definitions(bench_bark PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Forest batches (issue 10): 1,000 instances of 50 distinct 1,000-internode trees against
# the trees alone, with one and two PoCL devices.
add_executable(bench_batch bench_batch.cpp)
target_link_libraries(bench_batch PRIVATE cambium_batch)
target_compile_definitions(bench_batch PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Foliage (issue 24): leaf counts of every species preset and place() of 100,000 leaves
# (target <= 50 ms, one thread). No OpenCL.
add_executable(bench_foliage bench_foliage.cpp)
target_link_libraries(bench_foliage PRIVATE cambium_foliage cambium_spec cambium_skeleton cambium_species)
target_compile_definitions(bench_foliage PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Twigs (issue 24 part 1): how thin a twig the field's surface holds against the voxel,
# the measurement behind mesh::kTubeRadiusVoxels (docs/spec.md, "Twigs").
add_executable(bench_twigs bench_twigs.cpp)
target_link_libraries(bench_twigs PRIVATE cambium_engine cambium_test_support)

# Octahedral impostors (issue 26 part 2): time per impostor and bytes of the atlases.
add_executable(bench_impostor bench_impostor.cpp)
target_link_libraries(bench_impostor PRIVATE cambium_engine)

# Profiling aid (not a test): the default budgeted surface's stages (issue 21), through the
# engine, one request at a time.
add_executable(surface_probe surface_probe.cpp)
target_link_libraries(surface_probe PRIVATE cambium_engine)
target_compile_definitions(surface_probe PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
