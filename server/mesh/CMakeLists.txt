add_library(cambium_mesh STATIC mesher.cpp simplify.cpp distance.cpp surface.cpp twigs.cpp wind.cpp texture_space.cpp ridges.cpp lod_error.cpp)
target_link_libraries(cambium_mesh PUBLIC cambium_compute OpenVDB::openvdb TBB::tbb
  PRIVATE meshoptimizer::meshoptimizer)
