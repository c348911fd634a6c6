# Encoders: TriMesh -> Draco .drc and .glb (KHR_draco_mesh_compression), and decoders.
add_library(cambium_encode STATIC encode.cpp grid.cpp meshopt.cpp scene.cpp instances.cpp material.cpp features.cpp)
target_link_libraries(cambium_encode
  PUBLIC cambium_core cambium_spec
  PRIVATE draco::draco Eigen3::Eigen meshoptimizer::meshoptimizer)
