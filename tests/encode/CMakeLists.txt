# The mesh checker's own tests (closed cubes, torus, broken variants).
cambium_test(test_mesh_check SOURCES test_mesh_check.cpp)

# Encoder round trips, malformed input, draco_decoder CLI and glTF-Validator checks.
cambium_test(test_encode SOURCES test_encode.cpp LIBS cambium_encode cambium_preview)
target_compile_definitions(test_encode PRIVATE
  CAMBIUM_VALIDATE_GLTF_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/validate_gltf.mjs")

# Levels of detail: LOD chains of mesher output on one shared quantization grid.
cambium_test(test_lod SOURCES test_lod.cpp LIBS cambium_encode cambium_mesh cambium_spec cambium_skeleton)

# Real mesher output on its quantization grid: no degenerate triangle decodes (.drc, Draco and
# meshopt .glb), levels stay crack-free, meshopt round trips and validates.
cambium_test(test_grid SOURCES test_grid.cpp LIBS cambium_encode cambium_mesh cambium_spec cambium_skeleton meshoptimizer::meshoptimizer)
target_compile_definitions(test_grid PRIVATE
  CAMBIUM_VALIDATE_GLTF_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/validate_gltf.mjs")
