cambium_test(test_mesher SOURCES test_mesher.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
# Simplifier and LOD chains (meshoptimizer) on meshes made by the mesher.
cambium_test(test_simplify SOURCES test_simplify.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
cambium_test(test_surface SOURCES test_surface.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
# Twigs thinner than the grid as tubes (mesh/twigs.hpp; issue 24 part 1).
cambium_test(test_twigs SOURCES test_twigs.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
# Texture seams split and tangents from the uv map (mesh/texture_space.hpp; issue 25 part 1).
cambium_test(test_texture_space SOURCES test_texture_space.cpp LIBS cambium_mesh)
# A level of detail's deviation bounded by the tree's thickness (mesh/lod_error.hpp; issue 26 part 1).
cambium_test(test_lod_error SOURCES test_lod_error.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
